"""Bond-based PMB peridynamics on the lattice: bonds by offset, breaking rules, the force, the PD model."""

from jaxpd.pd.bonds import BondFamily as BondFamily
from jaxpd.pd.bonds import build_family as build_family
from jaxpd.pd.breaking import BreakingRule as BreakingRule
from jaxpd.pd.breaking import HardBreaking as HardBreaking
from jaxpd.pd.breaking import SigmoidBreaking as SigmoidBreaking
from jaxpd.pd.breaking import StraightThroughBreaking as StraightThroughBreaking
from jaxpd.pd.force import PDForce as PDForce
from jaxpd.pd.model import PDModel as PDModel
from jaxpd.pd.model import build_model as build_model
from jaxpd.pd.model import traction_load as traction_load
from jaxpd.pd.table import BondTable as BondTable
from jaxpd.pd.table import bond_table as bond_table
from jaxpd.pd.table import intact_flags as intact_flags
