"""pedmujoco: pedestrian-driver interaction at a zebra crossing, two RL agents under human constraints."""

from pedmujoco.env import CrossingEnv
from pedmujoco.geometry import SiteGeometry
from pedmujoco.params import Population
from pedmujoco.sim import SimConfig
from pedmujoco.start_states import EmbeddedStartSampler, StartState
from pedmujoco.variants import VARIANTS, Variant, get_variant

__all__ = [
    "CrossingEnv", "SiteGeometry", "Population", "SimConfig", "EmbeddedStartSampler",
    "StartState", "VARIANTS", "Variant", "get_variant",
]
