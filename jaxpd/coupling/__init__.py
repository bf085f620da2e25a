"""The XFEM/PD coupled model of the paper's §4."""

from jaxpd.coupling.model import CoupledModel as CoupledModel
from jaxpd.coupling.model import build_coupled_model as build_coupled_model
