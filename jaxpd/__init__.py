"""jaxpd: XFEM/peridynamics coupling for 2D dynamic crack propagation and branching, in JAX.

Importing jaxpd changes no global JAX setting: choose float64 yourself with
``jax.config.update("jax_enable_x64", True)`` (or ``jaxpd run --dtype float64``).
"""

from jaxpd._version import __version__ as __version__
from jaxpd.bonds import BondFamily as BondFamily
from jaxpd.bonds import build_family as build_family
from jaxpd.breaking import BreakingRule as BreakingRule
from jaxpd.breaking import HardBreaking as HardBreaking
from jaxpd.breaking import SigmoidBreaking as SigmoidBreaking
from jaxpd.breaking import StraightThroughBreaking as StraightThroughBreaking
from jaxpd.calibrate import MeanSpeed as MeanSpeed
from jaxpd.calibrate import SpeedHistory as SpeedHistory
from jaxpd.calibrate import calibrate as calibrate
from jaxpd.cases import CASES as CASES
from jaxpd.cases import branching as branching
from jaxpd.cases import crack_speed as crack_speed
from jaxpd.cases import get_case as get_case
from jaxpd.cases import kalthoff_winkler as kalthoff_winkler
from jaxpd.differentiable import observe_run as observe_run
from jaxpd.differentiable import soft_tip_x as soft_tip_x
from jaxpd.differentiable import window_slope as window_slope
from jaxpd.differentiable import with_parameters as with_parameters
from jaxpd.geometry import Lattice as Lattice
from jaxpd.geometry import Segment as Segment
from jaxpd.integrate import State as State
from jaxpd.integrate import advance as advance
from jaxpd.integrate import central_difference_step as central_difference_step
from jaxpd.integrate import initial_state as initial_state
from jaxpd.io import RunData as RunData
from jaxpd.io import read as read
from jaxpd.materials import Material as Material
from jaxpd.materials import critical_stretch as critical_stretch
from jaxpd.materials import duran50 as duran50
from jaxpd.materials import longitudinal_speed as longitudinal_speed
from jaxpd.materials import maraging_steel as maraging_steel
from jaxpd.materials import micromodulus as micromodulus
from jaxpd.materials import rayleigh_speed as rayleigh_speed
from jaxpd.materials import soda_lime as soda_lime
from jaxpd.model import Model as Model
from jaxpd.model import build_model as build_model
from jaxpd.model import traction_load as traction_load
from jaxpd.observe import crack_history as crack_history
from jaxpd.observe import crack_state as crack_state
from jaxpd.pd import PDForce as PDForce
from jaxpd.runner import InstabilityError as InstabilityError
from jaxpd.runner import Result as Result
from jaxpd.runner import resume as resume
from jaxpd.runner import run as run
from jaxpd.simulation import Simulation as Simulation
from jaxpd.simulation import make_simulation as make_simulation
from jaxpd.xdmf import write_xdmf as write_xdmf
from jaxpd.xfem import XFEMModel as XFEMModel
from jaxpd.xfem import build_xfem_model as build_xfem_model
from jaxpd import plot as plot
from jaxpd import xfem as xfem
