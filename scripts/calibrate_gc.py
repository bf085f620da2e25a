"""Calibrate G_c of soda-lime glass (14 MPa crack-speed plate) to a mean crack speed.

Fits G_c so that the mean speed of the straight-through (hard forward) model over 10–30 µs
is 1580 m/s, then reports the hard-breaking verification run at the fitted value. The last
line printed is a JSON object.

    python scripts/calibrate_gc.py [--case 1] [--steps 40]
"""

from __future__ import annotations

import argparse
import json
import time

import jaxpd
from jaxpd.grad import window_slope
from jaxpd.grad.calibration import MeanSpeed, calibrate, dump_times, mean_speed, tip_history
from jaxpd.pd import StraightThroughBreaking

TARGET = MeanSpeed(1580.0, 10e-6, 30e-6)
RULE = StraightThroughBreaking(tau=0.05)


def fit(case: int, steps: int, learning_rate: float) -> dict:
    """Run the fit on paper case ``case`` and return the JSON-ready report."""
    sim = jaxpd.crack_speed(case)
    start = float(sim.model.material.G_c)
    t0 = time.perf_counter()
    cal = calibrate(sim, TARGET, parameter="G_c", start=start, steps=steps, learning_rate=learning_rate, rule=RULE)
    wall = time.perf_counter() - t0
    soft = float(window_slope(dump_times(sim), tip_history(sim, cal.s_c, RULE), TARGET.t_start, TARGET.t_end))
    hard = cal.verification.cracks[0]
    return dict(case=case, target_speed_m_s=TARGET.speed, window_s=[TARGET.t_start, TARGET.t_end],
                start_G_c_J_m2=start, G_c_J_m2=cal.value, s_c=cal.s_c, n_steps=len(cal.history),
                final_loss=cal.history[-1][1], soft_mean_speed_m_s=soft,
                hard_mean_speed_m_s=mean_speed(hard.times, hard.speeds, TARGET.t_start, TARGET.t_end),
                hard_max_speed_m_s=hard.max_speed, history=[[v, l] for v, l in cal.history], wall_s=wall)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=int, default=1, choices=(1, 2))
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--learning-rate", type=float, default=0.05)
    args = parser.parse_args(argv)
    print(json.dumps(fit(args.case, args.steps, args.learning_rate)))


if __name__ == "__main__":
    main()
