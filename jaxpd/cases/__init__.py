"""The paper's examples as built-in cases, the studies built from them, and rebuilding a case's
run from its file."""

from jaxpd.cases.plates import CASES as CASES
from jaxpd.cases.plates import HORIZONS as HORIZONS
from jaxpd.cases.plates import MODELS as MODELS
from jaxpd.cases.plates import branching as branching
from jaxpd.cases.plates import crack_speed as crack_speed
from jaxpd.cases.plates import get_case as get_case
from jaxpd.cases.plates import kalthoff_winkler as kalthoff_winkler
from jaxpd.cases.recipes import from_recipe as from_recipe
from jaxpd.cases.recipes import resume as resume
from jaxpd.cases.recipes import simulation_of as simulation_of
from jaxpd.cases.studies import Study as Study
from jaxpd.cases.studies import delta_study as delta_study
from jaxpd.cases.studies import m_study as m_study
from jaxpd.cases.studies import parameter_study as parameter_study
