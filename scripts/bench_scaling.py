"""Benchmark how a run grows: with nodes on one device, and with devices for one plate.

Prints, as its last line, one JSON object:

- ``nodes``: one row per lattice spacing of the branching plate (pure PD, float32, δ = 4Δx,
  Δt = 25 ns × Δx / 0.25 mm): n_nodes, n_bonds, build_s, compile_s, ms_per_step,
  bond_updates_per_s (directed: two per bond and step), peak_rss_mb, bytes_per_node (peak RSS
  over nodes) and estimate_mb (the memory check's estimate before building,
  :func:`jaxpd.problem.discretise`). Each row is one fresh process; its steps are timed
  ``--repeats`` times after one compile, the median is reported.
- ``devices``: paper case 3 (float32) on 1 and on ``--devices`` devices, pure PD and coupled:
  ms_per_step, the median over ``--processes`` fresh processes per device count, run in turn
  (each the median of ``--repeats``), and the ratio one device / several, measured in the same
  invocation (``XLA_FLAGS=--xla_force_host_platform_device_count=N`` on a CPU).
- ``command``: with ``--command-dx``, the whole ``jaxpd run`` of that plate (dumps every 50
  steps into an HDF5 file): wall_s, peak_rss_mb, file_mb.

    python scripts/bench_scaling.py [--dx 0.25e-3 0.125e-3 62.5e-6 31.25e-6] [--steps 200]
        [--repeats 3] [--devices 2] [--device-steps 400] [--command-dx 31.25e-6] [--out FILE.json]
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

WORKER = r"""
import json, resource, statistics, sys, time
import jax
dx, steps, repeats, devices, model = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
import jaxpd
from jaxpd.problem.memory import memory_estimate
dt = 25e-9 * min(1.0, dx / 0.25e-3)  # the stable step shrinks with the refined lattice
t0 = time.perf_counter()
sim = jaxpd.branching(3, model=model, dx=dx, horizon=4 * dx, dt=dt, t_end=steps * dt)
sim = jaxpd.shard(sim, devices)
build = time.perf_counter() - t0
t1 = time.perf_counter()
compiled = jaxpd.simulate.lower(sim.model, sim.state, sim.scheme, sim.dt, n_steps=steps).compile()
compile_s = time.perf_counter() - t1
walls = []
for _ in range(repeats):
    t2 = time.perf_counter()
    out = compiled(sim.model, sim.state, sim.scheme, sim.dt)
    jax.block_until_ready(out)
    walls.append(time.perf_counter() - t2)
assert int(out.state.failed_step) < 0, out.result
n_bonds = sim.model.counts()["n_bonds"]
run_s = statistics.median(walls)
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps(dict(model=model, devices=devices, dx_m=dx, n_nodes=sim.lattice.n_nodes, n_bonds=n_bonds, n_steps=steps,
                      build_s=build, compile_s=compile_s, ms_per_step=1e3 * run_s / steps,
                      bond_updates_per_s=2 * n_bonds * steps / run_s, peak_rss_mb=rss / 1e6,
                      bytes_per_node=rss / sim.lattice.n_nodes,
                      estimate_mb=memory_estimate(sim.lattice, 4 * dx) / 1e6, repeats=repeats)))
"""


RSS_OF_CHILD = r"""
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, capture_output=True)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""


def measure(args: list, devices: int = 1) -> dict:
    """One fresh process of :data:`WORKER` with ``devices`` CPU devices; its last line is JSON."""
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    out = subprocess.run([sys.executable, "-c", WORKER, *map(str, args)], check=True, capture_output=True, text=True,
                         env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def command(dx: float, steps: int) -> dict:
    """The whole ``jaxpd run`` of the refined plate, dumping every 50 steps, in a child process."""
    dt = 25e-9 * min(1.0, dx / 0.25e-3)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.h5"
        t0 = time.perf_counter()
        # a fresh parent, so that its children's peak RSS is this command's alone
        rss = subprocess.run([sys.executable, "-c", RSS_OF_CHILD, "jaxpd", "run", "branching", "--case", "3",
                              "--dx", str(dx), "--horizon", str(4 * dx), "--dt", str(dt), "--t-end", str(steps * dt),
                              "--dump-interval", str(50 * dt), "--out", str(out), "--quiet", "--json"],
                             check=True, capture_output=True, text=True).stdout
        wall = time.perf_counter() - t0
        return dict(dx_m=dx, n_steps=steps, wall_s=wall, peak_rss_mb=float(rss.strip().splitlines()[-1]) / 1e6,
                    file_mb=out.stat().st_size / 1e6)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", nargs="*", type=float, default=[0.25e-3, 0.125e-3, 62.5e-6, 31.25e-6])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--devices", type=int, default=2)
    ap.add_argument("--device-steps", type=int, default=400)
    ap.add_argument("--processes", type=int, default=5, help="fresh processes per device count (medians)")
    ap.add_argument("--command-dx", type=float, default=None)
    ap.add_argument("--out", default=None, help="also write the JSON here (refused if it exists)")
    args = ap.parse_args()
    if args.out and Path(args.out).exists():
        sys.exit(f"bench_scaling.py: {args.out} exists; choose another --out")
    nodes = [measure([dx, args.steps, args.repeats, 1, "pd"]) for dx in args.dx]
    devices = []
    for model in ("pd", "coupled"):
        times = {1: [], args.devices: []}
        for _ in range(args.processes):  # fresh processes, one device count after the other
            for n in times:
                times[n].append(measure([0.25e-3, args.device_steps, args.repeats, n, model], n)["ms_per_step"])
        one, several = (statistics.median(times[n]) for n in times)
        devices.append(dict(model=model, devices=args.devices, ms_per_step_1=one, ms_per_step_n=several,
                            speedup=one / several, runs_1=times[1], runs_n=times[args.devices]))
    result = dict(cpu=os.cpu_count(), nodes=nodes, devices=devices,
                  command=None if args.command_dx is None else command(args.command_dx, args.steps))
    text = json.dumps(result)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
