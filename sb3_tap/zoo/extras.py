"""Optional dependencies of the zoo: import them or say, in one line, which extra installs them."""

from __future__ import annotations

import importlib
from types import ModuleType

from sb3_tap.zoo.errors import ZooError

#: module -> (extra of setup.cfg, what needs it)
EXTRAS: dict[str, tuple[str, str]] = {
    "ray": ("ray", "the Ray backend (--backend ray)"),
    "optuna": ("optuna", "sb3-tap optimize"),
}


def require(module: str) -> ModuleType:
    """Import an optional dependency, or raise a one-line ZooError naming the extra that installs it.

    :param module: the top-level module (``ray``, ``optuna``)
    :raises ZooError: when it is not installed
    """
    try:
        return importlib.import_module(module)
    except ImportError as error:
        extra, user = EXTRAS.get(module, (module, "this command"))
        raise ZooError(
            f'{user} needs {module}, which is not installed ({error}): pip install -e ".[{extra}]" (or pip install {module})'
        ) from error
