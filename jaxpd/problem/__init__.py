"""Your own plate: a problem description (body, cracks, point sets, loads, regions) that any model
is built from, problem files, and rebuilding a run from the problem its file stores."""

from jaxpd.problem.discretise import discretise as discretise
from jaxpd.problem.files import read_problem as read_problem
from jaxpd.problem.files import to_toml as to_toml
from jaxpd.problem.files import write_problem as write_problem
from jaxpd.problem.layout import Layout as Layout
from jaxpd.problem.layout import layout as layout
from jaxpd.problem.rebuild import resume as resume
from jaxpd.problem.rebuild import simulation_of as simulation_of
from jaxpd.problem.spec import Problem as Problem
