"""Package attributes imported on first use (PEP 562 ``__getattr__``), for packages whose public names live in heavy
submodules: ``import sb3_tap.zoo`` or ``import sb3_tap.common.settings`` then does not import every algorithm."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``, importing the submodule of a public name on its first use.

    :param package: the package's ``__name__``
    :param exports: public name -> the module that defines it
    :return: ``(__getattr__, __dir__)``, to assign at the package's module level
    """

    def __getattr__(name: str) -> Any:
        if name not in exports:
            # AttributeError, not ImportError: ``from package import submodule`` relies on it to import the submodule
            raise AttributeError(f"module {package!r} has no attribute {name!r} (its lazy names: {sorted(exports)})")
        value = getattr(importlib.import_module(exports[name]), name)
        setattr(sys.modules[package], name, value)  # later uses find it without coming back here
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
