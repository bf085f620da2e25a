"""The paper's examples as built-in cases (written as problems) and the studies built from them."""

from jaxpd.cases.plates import HORIZONS as HORIZONS
from jaxpd.cases.plates import MODELS as MODELS
from jaxpd.cases.plates import branching as branching
from jaxpd.cases.plates import crack_speed as crack_speed
from jaxpd.cases.plates import kalthoff_winkler as kalthoff_winkler
from jaxpd.cases.registry import CASES as CASES
from jaxpd.cases.registry import get_case as get_case
from jaxpd.cases.specimens import crack_face_pressure as crack_face_pressure
from jaxpd.cases.specimens import hole_plate as hole_plate
from jaxpd.cases.specimens import inclined_crack as inclined_crack
from jaxpd.cases.studies import Study as Study
from jaxpd.cases.studies import delta_study as delta_study
from jaxpd.cases.studies import m_study as m_study
from jaxpd.cases.studies import parameter_study as parameter_study
