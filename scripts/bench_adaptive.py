"""Pure PD against the adaptive XFE/PD division on a branching case: walls and crack facts, as JSON.

    python scripts/bench_adaptive.py [--case 2] [--dtype float32] [--window N]

Prints one JSON object: per model the build and run walls (s), the final tips and branch point
(mm), and for the adaptive run its switches and mean PD fraction of the lattice.
"""

import argparse
import json
import time

import jax

import jaxpd


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=int, default=2)
    parser.add_argument("--dtype", default="float32")
    parser.add_argument("--window", type=int, default=None, help="nodes per side of an adaptive window")
    args = parser.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    problem = jaxpd.Problem.from_dict(jaxpd.branching(args.case, dtype=args.dtype).config["problem"])
    options = {} if args.window is None else {"window": args.window}
    out = dict(case=args.case, dtype=args.dtype)
    for kind in ("pd", "adaptive"):
        start = time.perf_counter()
        spec = problem.replace(model={"kind": kind, **({"adaptive": options} if kind == "adaptive" else {})})
        sim = jaxpd.discretise(spec)
        built = time.perf_counter()
        result = jaxpd.run(sim, progress=False)
        done = time.perf_counter()
        crack = result.cracks[0]
        facts = dict(build_s=built - start, run_s=done - built, tips_mm=(crack.tips[-1] * 1e3).round(2).tolist(),
                     branch_mm=None if crack.branch_point is None else (crack.branch_point * 1e3).round(2).tolist())
        if kind == "adaptive":
            report = sim.adapt.report()
            facts.update(switches=len(report["switches"]), mean_pd_fraction=report["mean_pd_fraction"],
                         min_tip_clearance_m=report["min_tip_clearance_m"])
        out[kind] = facts
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
