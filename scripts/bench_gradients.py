"""Memory and wall time of forward- and reverse-mode gradients through a crack-speed run.

Soda-lime plate, paper case 1, 14 MPa, 40 µs at Δt = 25 ns (1600 steps), sigmoid breaking;
the observable is the soft mean crack speed over 10–30 µs. Three modes: ``plain`` (the value),
``forward`` (value and one jvp, along s_c), ``forward3`` (``jacfwd``: the three tangents
s_c, E, load at once) and ``reverse`` (value and gradient,
:func:`~jaxpd.grad.observe_run_reverse` with ``SNAPSHOTS`` stored states). Bytes are XLA's compiled memory analysis (temp +
argument + output); ``rss`` is the peak resident set of a fresh subprocess per mode. The last
line printed is a JSON object.

    python scripts/bench_gradients.py [--t-end 40e-6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxpd
from jaxpd.grad.calibration import nominal_theta, speed_function
from jaxpd.pd import SigmoidBreaking

MODES = ("plain", "forward", "forward3", "reverse")
WINDOW = (10e-6, 30e-6)
SNAPSHOTS = 8  # states kept by reverse mode: ≤ 6 runs of each of the 1600 steps


def mode_function(f, mode: str):
    """The jittable ``(model, history0, theta) -> outputs`` of ``mode`` built on ``f`` of
    :func:`~jaxpd.grad.calibration.speed_function`."""
    if mode == "plain":
        return f
    if mode == "forward":
        return lambda m, h, theta: jax.jvp(lambda p: f(m, h, p), (theta,), (jnp.zeros_like(theta).at[0].set(theta[0]),))
    if mode == "forward3":
        return lambda m, h, theta: jax.jacfwd(lambda p: f(m, h, p))(theta)
    return lambda m, h, theta: jax.value_and_grad(lambda p: f(m, h, p))(theta)


def setup(t_end: float, mode: str, dtype: str = "float32"):
    """``(f, model, history0, theta)`` of the benchmark run; ``f`` for reverse mode if ``mode`` is ``"reverse"``."""
    sim = jaxpd.crack_speed(1, t_end=t_end, dtype=dtype)
    t_start, t_stop = min(WINDOW[0], t_end / 2), min(WINDOW[1], t_end)
    snapshots = SNAPSHOTS if mode == "reverse" else None
    f, model, history0 = speed_function(sim, SigmoidBreaking(tau=0.05), t_start, t_stop, snapshots=snapshots)
    return f, model, history0, nominal_theta(sim)


def compiled_bytes(fn, *args) -> tuple[int, object]:
    """XLA's temp + argument + output bytes of ``jax.jit(fn)`` at ``args``, and the compiled function."""
    compiled = jax.jit(fn).lower(*args).compile()
    m = compiled.memory_analysis()
    return int(m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes), compiled


def measure(mode: str, t_end: float, repeats: int) -> dict:
    """Bytes, compile time and median wall time (s) of ``mode``."""
    f, model, history0, theta = setup(t_end, mode)
    t0 = time.perf_counter()
    nbytes, compiled = compiled_bytes(mode_function(f, mode), model, history0, theta)
    compile_s = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(model, history0, theta))
        walls.append(time.perf_counter() - t0)
    return dict(bytes=nbytes, compile_s=compile_s, wall_s=float(np.median(walls)))


def peak_rss(mode: str, t_end: float) -> int:
    """Peak RSS (bytes) of a fresh interpreter that compiles and runs ``mode`` once."""
    out = subprocess.run([sys.executable, __file__, "--child", mode, "--t-end", str(t_end)],
                         check=True, capture_output=True, text=True).stdout
    return int(out.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=40e-6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        measure(args.child, args.t_end, 1)
        print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
        return
    report = dict(case=1, t_end_s=args.t_end, n_steps=round(args.t_end / 25e-9), snapshots=SNAPSHOTS,
                  device=str(jax.devices()[0]))
    for mode in MODES:
        report[mode] = measure(mode, args.t_end, args.repeats)
        report[mode]["peak_rss_bytes"] = peak_rss(mode, args.t_end)
        print(mode, report[mode], file=sys.stderr, flush=True)
    for mode in MODES[1:]:
        report[f"{mode}_ratio"] = report[mode]["bytes"] / report["plain"]["bytes"]
        report[f"{mode}_rss_ratio"] = report[mode]["peak_rss_bytes"] / report["plain"]["peak_rss_bytes"]
    print(json.dumps(report))


if __name__ == "__main__":
    main()
