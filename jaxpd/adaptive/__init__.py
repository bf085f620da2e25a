"""Adaptive XFE/PD division: a PD region that follows the crack tips (the paper's §7 future work)."""

from jaxpd.adaptive.division import AdaptiveDivision as AdaptiveDivision
from jaxpd.adaptive.division import AdaptiveOptions as AdaptiveOptions
from jaxpd.adaptive.model import AdaptiveModel as AdaptiveModel
from jaxpd.adaptive.slots import SlotHistory as SlotHistory
