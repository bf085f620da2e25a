"""jaxpd: XFEM/peridynamics coupling for 2D dynamic crack propagation and branching, in JAX.

Importing jaxpd changes no global JAX setting: choose float64 yourself with
``jax.config.update("jax_enable_x64", True)`` (or ``jaxpd run --dtype float64``).

Layers (docs/architecture.md): ``geometry``, ``materials`` → ``model`` (the contract), ``schedule``
→ ``pd``, ``xfem``, ``coupling`` → ``solve`` (schemes, :func:`simulate`) → ``io``, ``run`` →
``problem`` (:func:`discretise`) → ``grad``, ``sweeps`` → ``cases`` → ``plot``, ``cli``.
"""

from jaxpd._version import __version__ as __version__
from jaxpd import grad as grad
from jaxpd import io as io
from jaxpd import plot as plot
from jaxpd import solve as solve
from jaxpd import sweeps as sweeps
from jaxpd import xfem as xfem
from jaxpd.cases import CASES as CASES
from jaxpd.cases import Study as Study
from jaxpd.cases import branching as branching
from jaxpd.cases import crack_face_pressure as crack_face_pressure
from jaxpd.cases import crack_speed as crack_speed
from jaxpd.cases import delta_study as delta_study
from jaxpd.cases import get_case as get_case
from jaxpd.cases import hole_plate as hole_plate
from jaxpd.cases import inclined_crack as inclined_crack
from jaxpd.cases import kalthoff_winkler as kalthoff_winkler
from jaxpd.cases import m_study as m_study
from jaxpd.cases import parameter_study as parameter_study
from jaxpd.compile_cache import enable_compile_cache as enable_compile_cache
from jaxpd.coupling import CoupledModel as CoupledModel
from jaxpd.coupling import build_coupled_model as build_coupled_model
from jaxpd.geometry import Lattice as Lattice
from jaxpd.geometry import Segment as Segment
from jaxpd.grad import MeanSpeed as MeanSpeed
from jaxpd.grad import SpeedHistory as SpeedHistory
from jaxpd.grad import calibrate as calibrate
from jaxpd.grad import observe_run as observe_run
from jaxpd.grad import observe_run_reverse as observe_run_reverse
from jaxpd.grad import soft_tip_x as soft_tip_x
from jaxpd.grad import window_slope as window_slope
from jaxpd.io import RunData as RunData
from jaxpd.io import SweepData as SweepData
from jaxpd.io import read as read
from jaxpd.io import read_sweep as read_sweep
from jaxpd.io import write_xdmf as write_xdmf
from jaxpd.materials import Material as Material
from jaxpd.materials import critical_stretch as critical_stretch
from jaxpd.materials import duran50 as duran50
from jaxpd.materials import fracture_energy as fracture_energy
from jaxpd.materials import longitudinal_speed as longitudinal_speed
from jaxpd.materials import maraging_steel as maraging_steel
from jaxpd.materials import micromodulus as micromodulus
from jaxpd.materials import rayleigh_speed as rayleigh_speed
from jaxpd.materials import soda_lime as soda_lime
from jaxpd.model import REGIONS as REGIONS
from jaxpd.model import AbstractModel as AbstractModel
from jaxpd.observe import crack_history as crack_history
from jaxpd.observe import crack_state as crack_state
from jaxpd.pd import BondFamily as BondFamily
from jaxpd.pd import BondTable as BondTable
from jaxpd.pd import BreakingRule as BreakingRule
from jaxpd.pd import HardBreaking as HardBreaking
from jaxpd.pd import PDForce as PDForce
from jaxpd.pd import PDModel as PDModel
from jaxpd.pd import SigmoidBreaking as SigmoidBreaking
from jaxpd.pd import StraightThroughBreaking as StraightThroughBreaking
from jaxpd.pd import bond_table as bond_table
from jaxpd.pd import build_family as build_family
from jaxpd.pd import build_model as build_model
from jaxpd.pd import intact_flags as intact_flags
from jaxpd.pd import traction_load as traction_load
from jaxpd.problem import Problem as Problem
from jaxpd.problem import discretise as discretise
from jaxpd.problem import read_problem as read_problem
from jaxpd.problem import resume as resume
from jaxpd.problem import write_problem as write_problem
from jaxpd.run import CapacityError as CapacityError
from jaxpd.run import InstabilityError as InstabilityError
from jaxpd.run import Result as Result
from jaxpd.run import RunError as RunError
from jaxpd.run import Simulation as Simulation
from jaxpd.run import SolverError as SolverError
from jaxpd.run import make_simulation as make_simulation
from jaxpd.run import run as run
from jaxpd.run import shard as shard
from jaxpd.run import spatial_mesh as spatial_mesh
from jaxpd.run import start_processes as start_processes
from jaxpd.solve import RESULTS as RESULTS
from jaxpd.solve import AbstractScheme as AbstractScheme
from jaxpd.solve import BinomialCheckpointAdjoint as BinomialCheckpointAdjoint
from jaxpd.solve import CentralDifference as CentralDifference
from jaxpd.solve import DirectAdjoint as DirectAdjoint
from jaxpd.solve import ImplicitNewmark as ImplicitNewmark
from jaxpd.solve import RecursiveCheckpointAdjoint as RecursiveCheckpointAdjoint
from jaxpd.solve import Solution as Solution
from jaxpd.solve import State as State
from jaxpd.solve import initial_state as initial_state
from jaxpd.solve import simulate as simulate
from jaxpd.sweeps import MemberResult as MemberResult
from jaxpd.sweeps import SweepResult as SweepResult
from jaxpd.sweeps import format_table as format_table
from jaxpd.sweeps import plan_buckets as plan_buckets
from jaxpd.sweeps import sweep as sweep
from jaxpd.xfem import XFEMModel as XFEMModel
from jaxpd.xfem import build_xfem_model as build_xfem_model
