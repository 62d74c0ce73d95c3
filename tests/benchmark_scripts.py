"""Load a script of ``benchmarks/`` as a module, for tests of its functions (the folder is not a package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"


def load_benchmark_script(name: str) -> ModuleType:
    """A fresh module of ``benchmarks/<name>.py`` (its globals can be patched without touching other tests)."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
