"""Time stepping: the state, the schemes, the adjoints and :func:`simulate`, the one jitted loop."""

from jaxpd.solve.adjoint import AbstractAdjoint as AbstractAdjoint
from jaxpd.solve.adjoint import BinomialCheckpointAdjoint as BinomialCheckpointAdjoint
from jaxpd.solve.adjoint import DirectAdjoint as DirectAdjoint
from jaxpd.solve.adjoint import RecursiveCheckpointAdjoint as RecursiveCheckpointAdjoint
from jaxpd.solve.results import RESULTS as RESULTS
from jaxpd.solve.schemes import AbstractScheme as AbstractScheme
from jaxpd.solve.schemes import CentralDifference as CentralDifference
from jaxpd.solve.schemes import ImplicitNewmark as ImplicitNewmark
from jaxpd.solve.simulate import Solution as Solution
from jaxpd.solve.simulate import simulate as simulate
from jaxpd.solve.state import Initial as Initial
from jaxpd.solve.state import State as State
from jaxpd.solve.state import initial_state as initial_state
