"""Coupled XFEM/PD vs pure PD on the branching plate (paper case 3 by default), same run.

Prints, as its last line, one JSON object: case, dtype, n_steps, pd_wall_s and coupled_wall_s
(compile + all steps, median of --repeats fresh processes), their run-only and compile parts,
build times, speedup = pd_wall_s / coupled_wall_s, run_speedup (steps only), node counts and
peak RSS. Members alternate (pd, coupled, pd, ...) so machine noise hits both alike.

    python scripts/bench_coupled.py [--case 3] [--steps 1840] [--repeats 3] [--dtype float32]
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
model, dtype, case, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
if dtype == "float64":
    jax.config.update("jax_enable_x64", True)
import jaxpd
t0 = time.perf_counter()
sim = jaxpd.branching(case, model=model, dtype=dtype, t_end=steps * 25e-9)
t_build = time.perf_counter() - t0
t1 = time.perf_counter()
compiled = jaxpd.simulate.lower(sim.model, sim.state, sim.scheme, sim.dt, n_steps=steps).compile()
t_compile = time.perf_counter() - t1
t2 = time.perf_counter()
out = compiled(sim.model, sim.state, sim.scheme, sim.dt)
jax.block_until_ready(out)
t_run = time.perf_counter() - t2
assert int(out.state.failed_step) < 0, out.result
counts = sim.model.counts()
print(json.dumps(dict(build_s=t_build, compile_s=t_compile, run_s=t_run, wall_s=t_compile + t_run,
                      n_pd_nodes=counts["n_pd_nodes"], n_xfe_nodes=counts["n_xfe_nodes"],
                      peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, default=3, choices=[1, 2, 3])
    ap.add_argument("--steps", type=int, default=1840)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    args = ap.parse_args()
    runs = {"pd": [], "coupled": []}
    for _ in range(args.repeats):
        for model in runs:
            runs[model].append(measure(WORKER, model, args.dtype, args.case, args.steps))
            print(json.dumps(dict(model=model, **runs[model][-1])), file=sys.stderr)

    def median(model, key):
        return statistics.median(r[key] for r in runs[model])

    row = dict(case=args.case, dtype=args.dtype, n_steps=args.steps, repeats=args.repeats)
    for model in runs:
        for key in ("wall_s", "run_s", "compile_s", "build_s"):
            row[f"{model}_{key}"] = median(model, key)
        row[f"{model}_peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs[model])
    row.update(n_pd_nodes=runs["coupled"][0]["n_pd_nodes"], n_xfe_nodes=runs["coupled"][0]["n_xfe_nodes"],
               speedup=row["pd_wall_s"] / row["coupled_wall_s"], run_speedup=row["pd_run_s"] / row["coupled_run_s"])
    print(json.dumps(row))


if __name__ == "__main__":
    main()
