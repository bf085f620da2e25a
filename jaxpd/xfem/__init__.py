"""XFEM on the uniform lattice: Q4 stencil elements, Heaviside / branch enrichment, lumped masses,
static verification solves, fracture post-processing (K_I, K_II, the mixed-mode kink angle) and the
critical time step."""

from jaxpd.xfem.cut import CrackTip as CrackTip
from jaxpd.xfem.cut import EnrichmentLayout as EnrichmentLayout
from jaxpd.xfem.cut import HEAVISIDE as HEAVISIDE
from jaxpd.xfem.cut import classify as classify
from jaxpd.xfem.cut import signed_distance as signed_distance
from jaxpd.xfem.element import constitutive_matrix as constitutive_matrix
from jaxpd.xfem.element import mirror_symmetric as mirror_symmetric
from jaxpd.xfem.element import q4_stiffness as q4_stiffness
from jaxpd.xfem.element import standard_force as standard_force
from jaxpd.xfem.enrichment import EnrichedBlock as EnrichedBlock
from jaxpd.xfem.enrichment import Enrichment as Enrichment
from jaxpd.xfem.enrichment import build_enrichment as build_enrichment
from jaxpd.xfem.enrichment import enriched_force as enriched_force
from jaxpd.xfem.enrichment import stiffness_action as stiffness_action
from jaxpd.xfem.fracture import crack_opening as crack_opening
from jaxpd.xfem.fracture import displacement_at as displacement_at
from jaxpd.xfem.fracture import stress_intensity as stress_intensity
from jaxpd.xfem.kink import mts_kink_angle as mts_kink_angle
from jaxpd.xfem.kink import plate_stress_intensity as plate_stress_intensity
from jaxpd.xfem.mass import inverse_mass as inverse_mass
from jaxpd.xfem.mass import lumped_mass as lumped_mass
from jaxpd.xfem.stability import critical_time_step as critical_time_step
from jaxpd.xfem.stability import max_eigenvalue as max_eigenvalue
from jaxpd.xfem.static import StaticSolution as StaticSolution
from jaxpd.xfem.static import assemble_stiffness as assemble_stiffness
from jaxpd.xfem.static import solve_static as solve_static
from jaxpd.xfem.model import AbstractLumpedModel as AbstractLumpedModel
from jaxpd.xfem.model import XFEMModel as XFEMModel
from jaxpd.xfem.model import build_xfem_model as build_xfem_model
