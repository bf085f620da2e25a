"""Where a step's time goes: the XLA operations of a built-in case's compiled steps, by wall time.

    python scripts/profile_step.py [--case 3] [--model pd|coupled|adaptive] [--dtype float32]
                                   [--steps 50] [--top 25] [--devices 1]

Runs ``--steps`` compiled steps of the branching case under ``jax.profiler`` (with XLA's CPU
operations traced, ``--xla_cpu_enable_xprof_traceme``) and prints, as its last line, one JSON
object: the operations (fusions, copies, slices, scatters) by total wall per step (ms), with how
many times each runs per step. The adaptive model is profiled with its region at the end of a
full run. Tracing adds a few microseconds to every operation, so many small operations look
dearer than they are untraced; compare operations within one profile, and walls with the
benchmarks (``bench_pd.py``, ``bench_adaptive.py``). With ``--devices N`` the plate is split over
N CPU devices (:func:`jaxpd.shard`; pure PD and coupled): the walls are summed over the devices,
each operation counted once per device, and the collectives' rendezvous and waits show as their
own spans.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import tempfile


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=int, default=3)
    parser.add_argument("--model", default="pd", choices=["pd", "coupled", "adaptive"])
    parser.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--devices", type=int, default=1, help="CPU devices to split the plate over (>= 1)")
    args = parser.parse_args()
    if args.devices < 1 or (args.devices > 1 and args.model == "adaptive"):
        parser.error(f"--devices must be >= 1 (1 for the adaptive model), got {args.devices}")
    return args


ARGS = parse_args()  # before JAX starts: the flags below set the device count and the tracing
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_xprof_traceme=true"
                           + f" --xla_force_host_platform_device_count={ARGS.devices}").strip()

import jax  # noqa: E402  (XLA_FLAGS must be set before JAX starts)

import jaxpd  # noqa: E402
from jaxpd.solve import simulate  # noqa: E402


#: Trace spans of Python frames (``$file:line``) and of the runtime around the operations.
RUNTIME_SPANS = ("$", "PjitFunction", "SlinkyThreadPool", "CommonPjRt", "PjRt")


def operation_walls(trace_dir: str, n_steps: int, top: int) -> list[dict]:
    """The ``top`` XLA operations of the perfetto trace under ``trace_dir``, ms per step."""
    path = sorted(glob.glob(os.path.join(trace_dir, "**", "*.trace.json.gz"), recursive=True))[-1]
    with gzip.open(path) as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    total, count = collections.Counter(), collections.Counter()
    for event in events:  # complete events of XLA operations: Python frames and runtime spans are left out
        name = event.get("name", "")
        if event.get("ph") == "X" and not name.startswith(RUNTIME_SPANS) and "Execute" not in name:
            total[name] += event.get("dur", 0)
            count[name] += 1
    return [dict(op=name, ms_per_step=us / 1e3 / n_steps, per_step=count[name] / n_steps)
            for name, us in total.most_common(top)]


def main() -> None:
    args = ARGS
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    sim = jaxpd.branching(args.case, model=args.model, dtype=args.dtype)
    if args.devices > 1:
        sim = jaxpd.shard(sim, args.devices)
    model, state = sim.model, sim.state
    if sim.adapt is not None:
        state = jaxpd.run(sim, progress=False, keep_fields=False).state
        model = sim.adapt.model
    steps = jax.jit(lambda m, s: simulate(m, s, sim.scheme, sim.dt, n_steps=args.steps).state)
    jax.block_until_ready(steps(model, state))  # compile outside the trace
    with tempfile.TemporaryDirectory() as trace_dir:
        with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
            jax.block_until_ready(steps(model, state))
        ops = operation_walls(trace_dir, args.steps, args.top)
    print(json.dumps(dict(case=args.case, model=args.model, dtype=args.dtype, steps=args.steps, devices=args.devices,
                          operations=ops)))


if __name__ == "__main__":
    main()
