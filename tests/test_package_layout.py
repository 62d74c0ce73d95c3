"""The package's layers: imports point one way, and the package root and ``common`` import their public names lazily."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_tap"

#: layer -> the layers of the package it must not import (the README's "Imports point one way")
FORBIDDEN = {
    "data": ("common", "collect", "tap", "baselines", "zoo"),
    "common": ("collect", "tap", "baselines", "zoo"),
    "collect": ("tap", "baselines", "zoo"),
    "tap": ("baselines", "collect", "zoo"),
    "baselines": ("tap", "collect", "zoo"),
}


def _imported_layers(path: Path) -> set[str]:
    """The ``sb3_tap`` subpackages a module imports (at any depth of its code: deferred imports count too)."""
    layers = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        layers.update(name.split(".")[1] for name in names if name.startswith("sb3_tap.") and name.count(".") >= 1)
    return layers


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_imports_point_one_way(layer: str) -> None:
    offending = {
        str(path.relative_to(PACKAGE)): sorted(_imported_layers(path) & set(FORBIDDEN[layer]))
        for path in sorted((PACKAGE / layer).rglob("*.py"))
    }
    offending = {path: layers for path, layers in offending.items() if layers}
    assert offending == {}, f"expected {layer}/ to import none of {FORBIDDEN[layer]}, got {offending}"


def test_the_cli_package_imports_no_algorithm() -> None:
    # A fresh interpreter: this one has imported everything already.
    code = (
        "import sys, sb3_tap.zoo, sb3_tap.zoo.config;"
        "print(sorted(m for m in ('torch', 'sb3_tap.tap', 'sb3_tap.baselines', 'sb3_tap.common.offline_algorithm')"
        " if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


@pytest.mark.parametrize("package", ["sb3_tap", "sb3_tap.common"])
def test_public_names_resolve_lazily(package: str) -> None:
    module = __import__(package, fromlist=["__all__"])
    for name in module.__all__:
        assert getattr(module, name) is not None and name in dir(module)
    with pytest.raises(AttributeError, match="has no attribute 'not_a_name'"):
        module.not_a_name  # noqa: B018
