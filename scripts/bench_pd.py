"""Benchmark the pure-PD engine on the branching plate (paper case 3 by default).

Prints, as its last line, a JSON list with one object per measurement: dtype, horizon_ratio
(δ/Δx), n_nodes, n_offsets, n_steps, n_bonds, bond_updates_per_s (directed: each bond counted
from both ends, median of --repeats runs), wall_s (whole run incl. compile, median), compile_s,
build_s, steps_per_s, peak_rss_mb. Each measurement runs in a fresh subprocess so compile time
and peak RSS are honest.

- ``--horizon-ratios 2 3 4 5 6 8``: δ = ratio × Δx on the case's lattice (Δx = 0.25 mm for
  case 3), one row per ratio and dtype.
- ``--dx 0.125e-3 62.5e-6``: the same plate refined (node count 4× per halving), δ = ratio × Δx,
  Δt = 25 ns × Δx / 0.25 mm below Δx = 0.25 mm (the stable step shrinks with Δx).

    python scripts/bench_pd.py [--case 3] [--steps 1840] [--repeats 3] [--dtypes float32 float64]
                               [--horizon-ratios 4] [--dx DX ...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from _bench import measure

WORKER = r"""
import json, resource, sys, time
import jax
dtype, case, steps, ratio, dx = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
if dtype == "float64":
    jax.config.update("jax_enable_x64", True)
import jaxpd
from jaxpd.cases import HORIZONS
dx = HORIZONS[case] / 4 if dx == "case" else float(dx)
dt = 25e-9 * min(1.0, dx / 0.25e-3)  # the stable step shrinks with the refined lattice
t0 = time.perf_counter()
sim = jaxpd.branching(case, dtype=dtype, dx=dx, horizon=ratio * dx, dt=dt, t_end=steps * dt)
t_build = time.perf_counter() - t0
model, state = sim.model, sim.state
t1 = time.perf_counter()
compiled = jaxpd.simulate.lower(model, state, sim.scheme, sim.dt, n_steps=steps).compile()
t_compile = time.perf_counter() - t1
t2 = time.perf_counter()
out = compiled(model, state, sim.scheme, sim.dt)
jax.block_until_ready(out)
t_run = time.perf_counter() - t2
assert int(out.state.failed_step) < 0, out.result
n_bonds = model.counts()["n_bonds"]
print(json.dumps(dict(dtype=dtype, n_nodes=sim.lattice.n_nodes, n_steps=steps, n_bonds=n_bonds,
                      n_offsets=model.pd.bonds.n_offsets, dx_m=dx, build_s=t_build, compile_s=t_compile, run_s=t_run,
                      wall_s=time.perf_counter() - t0,
                      peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""


def bench(dtype: str, case: int, steps: int, ratio: float, dx: str, repeats: int) -> dict:
    """One row: the median of ``repeats`` fresh-process runs."""
    runs = [measure(WORKER, dtype, case, steps, ratio, dx) for _ in range(repeats)]
    run_s = statistics.median(r["run_s"] for r in runs)
    first = runs[0]
    return dict(
        dtype=dtype, case=case, horizon_ratio=ratio, dx_m=first["dx_m"], n_nodes=first["n_nodes"],
        n_offsets=first["n_offsets"], n_steps=steps, n_bonds=first["n_bonds"],
        bond_updates_per_s=2 * first["n_bonds"] * steps / run_s, steps_per_s=steps / run_s, run_s=run_s,
        wall_s=statistics.median(r["wall_s"] for r in runs),
        compile_s=statistics.median(r["compile_s"] for r in runs),
        build_s=statistics.median(r["build_s"] for r in runs),
        peak_rss_mb=max(r["peak_rss_mb"] for r in runs), repeats=repeats,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, default=3, choices=[1, 2, 3])
    ap.add_argument("--steps", type=int, default=1840)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--horizon-ratios", nargs="+", type=float, default=[4.0])
    ap.add_argument("--dx", nargs="+", default=["case"], help="lattice spacings (m); 'case': the case's own")
    args = ap.parse_args()
    rows = []
    for dx in args.dx:
        for dtype in args.dtypes:
            for ratio in args.horizon_ratios:
                rows.append(bench(dtype, args.case, args.steps, ratio, dx, args.repeats))
                print(json.dumps(rows[-1]), file=sys.stderr)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
