"""Running a simulation on the host: the run description, where its arrays live (devices and
processes), the chunked loop with HDF5 output and checkpoints, and the summary."""

from jaxpd.run.devices import shard as shard
from jaxpd.run.devices import spatial_mesh as spatial_mesh
from jaxpd.run.devices import start_processes as start_processes
from jaxpd.run.runner import CapacityError as CapacityError
from jaxpd.run.runner import InstabilityError as InstabilityError
from jaxpd.run.runner import Result as Result
from jaxpd.run.runner import RunError as RunError
from jaxpd.run.runner import SolverError as SolverError
from jaxpd.run.runner import resume as resume
from jaxpd.run.runner import run as run
from jaxpd.run.simulation import SCHEMES as SCHEMES
from jaxpd.run.simulation import Simulation as Simulation
from jaxpd.run.simulation import make_simulation as make_simulation
from jaxpd.run.summary import summarize as summarize
from jaxpd.run.summary import summarize_simulation as summarize_simulation
