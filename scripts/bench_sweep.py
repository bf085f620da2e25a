"""Sweeps vs lone runs, measured in the same invocation.

1. ``loads``: 8 same-shape members (branching plate, paper case 2, loads 10–17 MPa) as one
   sweep program (``sweep``: the default grouping, one member per device on the CPU;
   ``sweep_2cpu``: the same with the CPU split into two XLA devices, as ``jaxpd sweep`` does on
   a 2-core machine; ``sweep_vmap8``: all 8 vmapped in one group) vs the same 8 run one after another with
   ``jaxpd.run`` (one process each way; the lone runs share one compiled program).
2. ``delta``: the mixed-shape δ-study (cases 1–3, buckets by padded size; one and two CPU
   devices) vs the sum of its members run alone, one after another.

Each way runs in a fresh process, ``--repeats`` times, alternating; walls include compilation
and the host loop (dumps every 2 µs, summaries), not the model builds. Prints, as its last line,
one JSON object: median walls (s), ``loads_speedup`` = sequential / sweep (target ≥ 1.0 on
a 2-core CPU), ``loads_2cpu_speedup`` and ``loads_vmap8_speedup`` likewise, ``delta_cost_ratio`` =
sweep / sum of lone runs (target ≤ 1.3), ``delta_2cpu_cost_ratio``, and the peak RSS
(MB) of every way.

    python scripts/bench_sweep.py [--repeats 3] [--t-end 46e-6] [--dtype float32]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from _bench import measure

WORKER = r"""
import json, os, resource, sys, time
study, way, dtype, t_end = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
if way == "sweep_2cpu":
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
import jax
if dtype == "float64":
    jax.config.update("jax_enable_x64", True)
import jaxpd
from jaxpd.cases import delta_study, parameter_study
if study == "loads":
    members = parameter_study("branching", "load", [1e6 * v for v in range(10, 18)], case=2, dtype=dtype, t_end=t_end)
else:
    members = delta_study("branching", dtype=dtype, t_end=t_end)
t0 = time.perf_counter()
if way.startswith("sweep"):
    result = members.run(progress=False, batch_size=8 if way == "sweep_vmap8" else None)
    ok = all(m.status == "ok" for m in result.members)
    n_buckets = len(result.buckets)
else:
    ok = all(jaxpd.run(sim, progress=False).summary["status"] == "ok" for sim in members.simulations)
    n_buckets = len(members.simulations)
wall = time.perf_counter() - t0
assert ok
print(json.dumps(dict(wall_s=wall, n_programs=n_buckets,
                      peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""

WAYS = (("loads", "sweep"), ("loads", "sweep_2cpu"), ("loads", "sweep_vmap8"), ("loads", "alone"), ("delta", "sweep"),
        ("delta", "sweep_2cpu"), ("delta", "alone"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=46e-6)
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    args = ap.parse_args()
    runs = {way: [] for way in WAYS}
    for _ in range(args.repeats):
        for way in WAYS:
            runs[way].append(measure(WORKER, *way, args.dtype, args.t_end))
            print(json.dumps(dict(study=way[0], way=way[1], **runs[way][-1])), file=sys.stderr)

    def median(way, key="wall_s"):
        return statistics.median(r[key] for r in runs[way])

    row = dict(dtype=args.dtype, t_end_s=args.t_end, repeats=args.repeats, n_load_members=8)
    for study, way in WAYS:
        row[f"{study}_{way}_wall_s"] = median((study, way))
        row[f"{study}_{way}_peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs[(study, way)])
    row["delta_sweep_programs"] = runs[("delta", "sweep")][0]["n_programs"]
    row["loads_speedup"] = row["loads_alone_wall_s"] / row["loads_sweep_wall_s"]
    row["loads_vmap8_speedup"] = row["loads_alone_wall_s"] / row["loads_sweep_vmap8_wall_s"]
    row["loads_2cpu_speedup"] = row["loads_alone_wall_s"] / row["loads_sweep_2cpu_wall_s"]
    row["delta_2cpu_cost_ratio"] = row["delta_sweep_2cpu_wall_s"] / row["delta_alone_wall_s"]
    row["delta_cost_ratio"] = row["delta_sweep_wall_s"] / row["delta_alone_wall_s"]
    print(json.dumps(row))


if __name__ == "__main__":
    main()
