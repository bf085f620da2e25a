"""Gradients through runs: smooth crack observables, differentiable runs, calibration with optax."""

from jaxpd.grad.adaptive import observe_adaptive as observe_adaptive
from jaxpd.grad.calibration import Calibration as Calibration
from jaxpd.grad.calibration import MeanSpeed as MeanSpeed
from jaxpd.grad.calibration import SpeedHistory as SpeedHistory
from jaxpd.grad.calibration import calibrate as calibrate
from jaxpd.grad.observables import observe_run as observe_run
from jaxpd.grad.observables import observe_run_reverse as observe_run_reverse
from jaxpd.grad.observables import soft_tip_x as soft_tip_x
from jaxpd.grad.observables import tip_observable as tip_observable
from jaxpd.grad.observables import window_slope as window_slope
