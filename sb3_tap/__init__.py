"""sb3_tap: the Trajectory Autoencoding Planner (TAP) and offline RL baselines for Stable-Baselines3."""

from sb3_tap.version import __version__

__all__ = ["__version__"]
