"""Pure PD, the static coupled model and the adaptive XFE/PD division on a branching case, as JSON.

    python scripts/bench_adaptive.py [--case 3] [--dtype float32] [--steps 200] [--repeats 7]

Prints one JSON object. Per model: ``whole_s``, the wall of building and running the case (one
run: compiles, switches and dumps included); ``steps_ms``, the median over ``--repeats`` of the
wall per step of ``--steps`` steps of the compiled loop from the run's final state (the adaptive
model with its final region), the three models' loops timed in alternating rounds so that the
machine's slow and fast minutes fall on all of them alike; the final tips and branch point (mm).
The adaptive entry adds its switches, the mean PD fraction of the lattice over the run's steps
and the PD capacity (nodes).
Ratios (pure PD over the others, and coupled over adaptive for the whole run; above 1: the
other is faster) are of numbers measured in this one process.
"""

import argparse
import json
import statistics
import time

import jax

import jaxpd
from jaxpd.solve import simulate
from jaxpd.solve.adjoint import DirectAdjoint


def _step_loop(model, state, sim, n_steps: int):
    """A timer of ``n_steps`` compiled steps from ``state``: each call returns the wall per step (ms)."""
    def once():
        start = time.perf_counter()
        jax.block_until_ready(simulate(model, state, sim.scheme, sim.dt, n_steps=n_steps,
                                       adjoint=DirectAdjoint()).state)
        return (time.perf_counter() - start) / n_steps * 1e3

    once()  # compile
    return once


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=int, default=3)
    parser.add_argument("--dtype", default="float32")
    parser.add_argument("--steps", type=int, default=200, help="steps per timed loop")
    parser.add_argument("--repeats", type=int, default=7, help="timed rounds of the three loops (medians are kept)")
    args = parser.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    out = dict(case=args.case, dtype=args.dtype, steps=args.steps, repeats=args.repeats)
    loops = {}
    for kind in ("pd", "coupled", "adaptive"):
        start = time.perf_counter()
        sim = jaxpd.branching(args.case, dtype=args.dtype, model=kind)
        result = jaxpd.run(sim, progress=False)
        whole = time.perf_counter() - start
        model = sim.model if sim.adapt is None else sim.adapt.model
        crack = result.cracks[0]
        loops[kind] = _step_loop(model, result.state, sim, args.steps)
        facts = dict(whole_s=whole, tips_mm=(crack.tips[-1] * 1e3).round(2).tolist(),
                     branch_mm=None if crack.branch_point is None else (crack.branch_point * 1e3).round(2).tolist())
        if sim.adapt is not None:
            report = sim.adapt.report()
            facts.update(switches=len(report["switches"]), mean_pd_fraction=report["mean_pd_fraction"],
                         pd_capacity=report["pd_capacity"])
        out[kind] = facts
    walls = {kind: [] for kind in loops}
    for _ in range(args.repeats):
        for kind, once in loops.items():
            walls[kind].append(once())
    for kind, wall in walls.items():
        out[kind]["steps_ms"] = statistics.median(wall)
    for kind in ("coupled", "adaptive"):
        out[f"pd_over_{kind}"] = dict(whole=out["pd"]["whole_s"] / out[kind]["whole_s"],
                                      steps=out["pd"]["steps_ms"] / out[kind]["steps_ms"])
    out["coupled_over_adaptive_whole"] = out["coupled"]["whole_s"] / out["adaptive"]["whole_s"]
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
