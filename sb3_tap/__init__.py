"""sb3_tap: the Trajectory Autoencoding Planner (TAP) and offline RL baselines for Stable-Baselines3."""

from sb3_tap._lazy import lazy_exports
from sb3_tap.version import __version__

# The algorithms are imported on first use (``from sb3_tap import TAP`` works as before), not with the package: every
# submodule's import runs this file first, and eager imports here made ``import sb3_tap.zoo`` (the CLI, whose registry
# imports an algorithm only when it is asked for), ``sb3_tap.data`` and ``sb3_tap.collect`` import all of the
# algorithms too.
__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "BC": "sb3_tap.baselines",
        "CQL": "sb3_tap.baselines",
        "IQL": "sb3_tap.baselines",
        "TD3BC": "sb3_tap.baselines",
        "TAP": "sb3_tap.tap",
    },
)

__all__ = ["BC", "CQL", "IQL", "TAP", "TD3BC", "__version__"]
