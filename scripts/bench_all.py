"""Every performance figure of the project in one run: one JSON table (the README's performance
section is written from it, and ``scripts/plot_perf.py`` draws it).

Rows (each measured here, in this invocation, on this machine):

- ``pd_ratio``: pure-PD throughput (directed bond updates/s) vs δ/Δx = 2…8 on the branching
  plate at Δx = 0.5 mm, float32, 1840 steps, medians of 5 (``bench_pd.py --case 2 --horizon-ratios ...``).
- ``pd_case3``: ``bench_pd.py`` case 3, float32 and float64.
- ``pd_nodes``: throughput vs node count (Δx = 0.25 mm … 62.5 µm: 64k to 1M nodes), float32.
- ``coupled``: ``bench_coupled.py`` case 3 float32: steps-only speed-up and build times.
- ``command``: whole ``jaxpd run branching --case 3`` commands, ``--model pd`` vs ``--model coupled``,
  with an empty compilation cache (first run) and with the cache filled (second run); and
  ``jaxpd run branching --case 1`` first and second run.
- ``sweep``: ``bench_sweep.py`` (8 loads as one vmapped program vs one after another).
- ``symmetry``: coupled branching float32 cases 2 and 3: the two final tips (a mirror pair about
  y = 20 mm) against float64.

With ``--baseline DIR`` (a checkout of an earlier version), the δ/Δx row is measured for it too.

Prints the JSON object as its last line and, with ``--out FILE.json``, writes it there (refusing
to replace an existing file).

    python scripts/bench_all.py [--repeats 3] [--quick] [--out perf.json] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _bench import measure

HERE = Path(__file__).resolve().parent

SYMMETRY = r"""
import json, sys
import jax
case, dtype = int(sys.argv[1]), sys.argv[2]
if dtype == "float64":
    jax.config.update("jax_enable_x64", True)
import jaxpd
result = jaxpd.run(jaxpd.branching(case, model="coupled", dtype=dtype), progress=False, keep_fields=False)
crack = result.summary["cracks"][0]
print(json.dumps(dict(case=case, dtype=dtype, tip_x_m=crack["tip_x_m"], tip_y_m=crack["tip_y_m"])))
"""


def script(name: str, *args, cwd=None) -> object:
    """The JSON last line of ``scripts/NAME`` run with ``args`` (in directory ``cwd``: its workers
    import the jaxpd found there first)."""
    out = subprocess.run([sys.executable, str(HERE / name), *map(str, args)], check=True, capture_output=True,
                         text=True, cwd=cwd).stdout
    return json.loads(out.strip().splitlines()[-1])


def command_wall(args: list[str], cache: str | None) -> float:
    """Wall time (s) of one ``jaxpd`` command in a fresh process; ``cache`` a compilation-cache
    directory, or None for no cache."""
    env = dict(os.environ, JAXPD_COMPILE_CACHE=cache or "off")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "jaxpd.cli", *args, "--out", str(Path(tmp) / "run.h5"), "--quiet"],
                       check=True, env=env, capture_output=True)
        return time.perf_counter() - t0


def commands(repeats: int) -> dict:
    """First-run (empty cache) and second-run (filled cache) walls of the whole commands, medians."""
    ways = {"case3_pd": ["run", "branching", "--case", "3", "--model", "pd"],
            "case3_coupled": ["run", "branching", "--case", "3", "--model", "coupled"],
            "case1_pd": ["run", "branching", "--case", "1"]}
    walls = {f"{name}_{run}_s": [] for name in ways for run in ("first", "second")}
    for _ in range(repeats):
        for name, args in ways.items():
            with tempfile.TemporaryDirectory() as cache:
                walls[f"{name}_first_s"].append(command_wall(args, cache))
                walls[f"{name}_second_s"].append(command_wall(args, cache))
    row = {key: statistics.median(v) for key, v in walls.items()}
    row["case3_coupled_over_pd_first"] = row["case3_coupled_first_s"] / row["case3_pd_first_s"]
    row["case3_coupled_over_pd_second"] = row["case3_coupled_second_s"] / row["case3_pd_second_s"]
    return row


def symmetry() -> list[dict]:
    """Final tips of coupled case 2 and 3 in float32 and float64, and their mirror asymmetry."""
    rows = []
    for case in (2, 3):
        runs = {dtype: measure(SYMMETRY, case, dtype) for dtype in ("float32", "float64")}
        for dtype, r in runs.items():
            xs = sorted(r["tip_x_m"])
            rows.append(dict(case=case, dtype=dtype, tips_x_m=r["tip_x_m"], tips_y_m=r["tip_y_m"],
                             mirror_gap_x_m=xs[-1] - xs[0] if len(xs) > 1 else 0.0))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats (a smoke run, not for the README)")
    ap.add_argument("--out", default=None, help="also write the JSON here (must not exist)")
    ap.add_argument("--baseline", default=None, metavar="DIR",
                    help="a checkout of an earlier jaxpd: its δ/Δx row is measured too (pd_ratio_baseline, 400 steps)")
    args = ap.parse_args()
    if args.out and Path(args.out).exists():
        sys.exit(f"bench_all.py: error: --out {args.out} exists; choose another name")
    reps = 1 if args.quick else args.repeats
    steps = 100 if args.quick else 1840
    table = dict(python=sys.version.split()[0], cpus=os.cpu_count(), repeats=reps)
    table["pd_ratio"] = script("bench_pd.py", "--case", 2, "--steps", steps, "--repeats", 1 if args.quick else 5,
                               "--dtypes", "float32", "--horizon-ratios", 2, 3, 4, 5, 6, 8)
    if args.baseline:
        table["pd_ratio_baseline"] = script("bench_pd.py", "--case", 2, "--steps", 400, "--repeats", reps,
                                            "--dtypes", "float32", "--horizon-ratios", 2, 3, 4, 5, 6, 8,
                                            cwd=args.baseline)
    table["pd_case3"] = script("bench_pd.py", "--case", 3, "--steps", 1840 if not args.quick else 200,
                               "--repeats", reps)
    table["pd_nodes"] = script("bench_pd.py", "--case", 3, "--steps", 100, "--repeats", reps, "--dtypes", "float32",
                               "--dx", 0.25e-3, 0.125e-3, 62.5e-6)
    table["coupled"] = script("bench_coupled.py", "--case", 3, "--steps", 600, "--repeats", reps)
    table["command"] = commands(reps)
    if not args.quick:
        table["sweep"] = script("bench_sweep.py", "--repeats", 1)
        table["symmetry"] = symmetry()
    text = json.dumps(table)
    if args.out:
        with open(args.out, "x") as f:
            f.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
