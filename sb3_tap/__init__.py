"""sb3_tap: the Trajectory Autoencoding Planner (TAP) and offline RL baselines for Stable-Baselines3."""

from sb3_tap.baselines import BC, CQL, IQL, TD3BC
from sb3_tap.tap import TAP
from sb3_tap.version import __version__

__all__ = ["BC", "CQL", "IQL", "TAP", "TD3BC", "__version__"]
