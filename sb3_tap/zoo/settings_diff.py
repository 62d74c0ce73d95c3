"""What differs between a run's saved hyper-parameters (``config.yml``) and what the YAML files now give it.

One comparison serves every caller: resuming a run (``train``), the sweep's warnings about finished runs, and
``--replan``'s test that only planning settings changed. It compares ``policy_kwargs`` entry by entry
(``policy_kwargs.NAME``: TT's planning settings are its policy's arguments). A key that one side leaves out counts as
the default it trained with: the algorithm constructor's for a top-level key, the policy constructor's for a
``policy_kwargs`` entry (except the policy arguments the algorithm sets itself, its ``policy_arguments``). A saved
``config.yml`` holds only the keys the files set, so setting a key to its default in the files later is no change.
The defaults are today's code's: a run saved before a default changed compares with the new default (config.yml
does not record defaults).
"""

from __future__ import annotations

import copy
import functools
from typing import Any

from sb3_tap.zoo.config import activation_class, constructor_parameters, yaml_plain
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import canonical_algo, get_algo_class

#: A setting one side leaves out and that has no constructor default to stand in for it.
MISSING: Any = type("Missing", (), {"__repr__": lambda self: "<default>"})()


def flat_settings(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """Top-level keys as they are, ``policy_kwargs`` entries as ``policy_kwargs.NAME``.

    :param hyperparams: resolved hyper-parameters or a loaded ``config.yml``
    """
    flat = {key: value for key, value in hyperparams.items() if key != "policy_kwargs"}
    policy_kwargs = hyperparams.get("policy_kwargs")
    if isinstance(policy_kwargs, dict):
        flat.update({f"policy_kwargs.{key}": value for key, value in policy_kwargs.items()})
    elif policy_kwargs is not None:
        flat["policy_kwargs"] = policy_kwargs
    return flat


def _parameter_defaults(cls: type) -> dict[str, Any]:
    # constructor_parameters follows **kwargs up the class hierarchy: OfflineAlgorithm's settings have defaults too
    parameters = constructor_parameters(cls).items()
    return {key: yaml_plain(parameter.default) for key, parameter in parameters if parameter.default is not parameter.empty}


def _comparable(key: str, value: Any) -> Any:
    """``value`` as the constructor receives it, where YAML spells it differently (``activation_fn: relu``)."""
    if key.endswith("activation_fn") and isinstance(value, str):
        try:
            return activation_class(value)
        except ZooError:
            return value  # the config check reports it; here it only differs
    return value


@functools.cache
def _defaults(algo: str, policy: str | None) -> dict[str, Any]:
    # Cached: the signatures do not change within a process, and a sweep asks once per finished run.
    algo_class = get_algo_class(algo)
    defaults = _parameter_defaults(algo_class)
    policy_class = getattr(algo_class, "policy_aliases", {}).get(policy) if policy is not None else None
    if policy_class is not None:
        own = set(algo_class.policy_arguments)  # left out of policy_kwargs, these take the algorithm's value
        policy_defaults = _parameter_defaults(policy_class).items()
        defaults.update({f"policy_kwargs.{key}": value for key, value in policy_defaults if key not in own})
    return defaults


def default_settings(algo: str, policy: Any = "MlpPolicy") -> dict[str, Any]:
    """The settings a run of ``algo`` gets for the keys it leaves out, in :func:`flat_settings`' names.

    :param algo: registry name or alias
    :param policy: the run's ``policy`` (an alias of the algorithm's ``policy_aliases`` adds its policy's
        ``policy_kwargs`` defaults; anything else adds none)
    """
    # a deep copy: list defaults (betas, net_arch) must not be shared with the cache
    return copy.deepcopy(_defaults(canonical_algo(algo), policy if isinstance(policy, str) else None))


def setting_differences(saved: dict[str, Any], current: dict[str, Any], algo: str | None = None) -> dict[str, tuple[Any, Any]]:
    """The settings whose values differ, flat name -> (saved value, current value), in sorted order; a value a side
    leaves out is its default (:data:`MISSING` where there is none).

    :param saved: the run's ``config.yml``
    :param current: freshly resolved hyper-parameters
    :param algo: the run's algorithm; without it a key one side leaves out always differs
    """
    old, new = flat_settings(yaml_plain(saved)), flat_settings(yaml_plain(current))
    old_defaults = default_settings(algo, saved.get("policy", "MlpPolicy")) if algo else {}
    new_defaults = default_settings(algo, current.get("policy", "MlpPolicy")) if algo else {}
    differences = {}
    for key in sorted({*old, *new}):
        before, after = old.get(key, old_defaults.get(key, MISSING)), new.get(key, new_defaults.get(key, MISSING))
        if _comparable(key, before) != _comparable(key, after):
            differences[key] = (before, after)
    return differences
