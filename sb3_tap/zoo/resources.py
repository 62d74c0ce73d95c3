"""What one run asks a Ray cluster for: the ``resources:`` sections of ``zoo_configs/<algo>.yml``.

::

    resources:                 # every run of the algorithm
      num_cpus: 1              # Ray's task resources (fractions allowed); the run uses int(num_cpus) torch threads
      num_gpus: 0
      cuda: {num_gpus: 1}      # merged on top when the sweep runs with --device cuda (or cuda:N)
    profiles:
      cpu:
        resources: {num_cpus: 1}   # a profile's resources override the file's (its extends parent first)

Without any section a run asks for one CPU, and on CUDA for one GPU as well.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_tap.common.settings import is_integer, is_number
from sb3_tap.zoo.config import (
    PROFILES_KEY,
    RESOURCES_KEY,
    _profile_chain,
    check_mapping,
    default_config_dir,
    load_yaml,
)
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import canonical_algo, suggestion

CUDA_KEY = "cuda"
#: resource -> (check, what is expected)
RESOURCE_CHECKS: dict[str, tuple[Any, str]] = {
    "num_cpus": (lambda v: is_number(v) and v > 0, "a number > 0"),
    "num_gpus": (lambda v: is_number(v) and v >= 0, "a number >= 0"),
    "memory": (lambda v: is_integer(v) and v >= 0, "an integer number of bytes >= 0"),
}
DEFAULT_RESOURCES: dict[str, Any] = {"num_cpus": 1, "num_gpus": 0, CUDA_KEY: {"num_gpus": 1}}


def check_resources(value: Any, where: str, nested: bool = True) -> dict[str, Any]:
    """A ``resources:`` mapping, checked (unknown keys, bad values: one-line errors).

    :param value: the YAML value
    :param where: where it was read, for the message
    :param nested: whether a ``cuda:`` sub-mapping is allowed
    :raises ZooError: for a bad section
    """
    resources = check_mapping(value, where)
    allowed = [*RESOURCE_CHECKS, *([CUDA_KEY] if nested else [])]
    for key, item in resources.items():
        if key == CUDA_KEY and nested:
            check_resources(item, f"{where}.{CUDA_KEY}", nested=False)
            continue
        if key not in RESOURCE_CHECKS:
            raise ZooError(f"unknown key {key!r} in {where}{suggestion(str(key), allowed)}; expected {', '.join(allowed)}")
        check, expected = RESOURCE_CHECKS[key]
        if not check(item):
            raise ZooError(f"{where}.{key} must be {expected}, got {item!r}")
    return resources


def run_resources(
    algo: str, profile: str | None = None, device: str = "auto", config_dir: str | Path | None = None
) -> dict[str, Any]:
    """Ray task options (``num_cpus``, ``num_gpus``, ``memory``) of one run of ``algo`` with ``profile``.

    :param algo: algorithm name
    :param profile: the run's profile (its ``resources`` and its parents' override the file's)
    :param device: the run's torch device; ``cuda``/``cuda:N`` adds each layer's ``cuda:`` values
    :param config_dir: folder of the YAML files
    :raises ZooError: for a bad ``resources`` section or an unknown profile
    """
    algo = canonical_algo(algo)
    path = Path(config_dir or default_config_dir()) / f"{algo}.yml"
    content = check_mapping(load_yaml(path), str(path))
    layers = [DEFAULT_RESOURCES, check_resources(content.get(RESOURCES_KEY), f"{RESOURCES_KEY} of {path}")]
    if profile:
        profiles = check_mapping(content.get(PROFILES_KEY), f"{path}: {PROFILES_KEY!r}")
        for name, sections in _profile_chain(profiles, profile, path):
            where = f"{PROFILES_KEY}.{name}.{RESOURCES_KEY} of {path}"
            layers.append(check_resources(sections.get(RESOURCES_KEY), where))
    merged: dict[str, Any] = {}
    for layer in layers:
        merged.update({key: value for key, value in layer.items() if key != CUDA_KEY})
    if str(device).startswith("cuda"):
        for layer in layers:
            merged.update(layer.get(CUDA_KEY) or {})
    return merged


def torch_threads(resources: dict[str, Any]) -> int:
    """Torch threads of a run given its resources: ``int(num_cpus)``, at least 1.

    :param resources: the run's resources
    """
    return max(1, int(resources.get("num_cpus", 1)))
