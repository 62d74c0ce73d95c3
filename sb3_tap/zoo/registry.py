"""Names of the algorithms the zoo trains, imported on first use, and their registration in rl_zoo3.

``ALGOS`` maps a short lowercase name (``tap``, ``iql``, ...) to ``"module:Class"``; :func:`get_algo_class` imports the
class only when it is asked for, so that ``sb3-tap --help`` or a YAML check does not pay for every algorithm's import.
"""

from __future__ import annotations

import difflib
import importlib
from typing import Any

from sb3_tap.zoo.errors import ZooError

#: Short name -> "module:Class" of every algorithm the zoo knows.
ALGOS: dict[str, str] = {
    "tap": "sb3_tap.tap:TAP",
    "bc": "sb3_tap.baselines.bc:BC",
    "iql": "sb3_tap.baselines.iql:IQL",
    "cql": "sb3_tap.baselines.cql:CQL",
    "td3bc": "sb3_tap.baselines.td3bc:TD3BC",
    "tt": "sb3_tap.baselines.tt:TT",
}

#: Other spellings accepted on the command line and in sweep files.
ALIASES: dict[str, str] = {"td3+bc": "td3bc", "td3_bc": "td3bc", "td3-bc": "td3bc"}

#: How the algorithms are named in tables and plots (the paper's spelling).
DISPLAY_NAMES: dict[str, str] = {"tap": "TAP", "bc": "BC", "iql": "IQL", "cql": "CQL", "td3bc": "TD3+BC", "tt": "TT"}


def suggestion(name: str, choices: list[str] | tuple[str, ...] | set[str]) -> str:
    """A `` (did you mean 'x'?)`` hint naming the closest of ``choices``, or an empty string when none is close.

    :param name: what the user wrote
    :param choices: the valid names
    """
    close = difflib.get_close_matches(name, sorted(choices), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def canonical_algo(name: str) -> str:
    """The registry name of ``name`` (case-insensitive, aliases resolved).

    :param name: algorithm name as written by the user, e.g. ``"TAP"`` or ``"td3+bc"``
    :raises ZooError: for an unknown name, with the closest known name
    """
    key = name.lower()
    key = ALIASES.get(key, key)
    if key not in ALGOS:
        raise ZooError(f"unknown algorithm {name!r}{suggestion(key, [*ALGOS, *ALIASES])}; known: {', '.join(ALGOS)}")
    return key


def get_algo_class(name: str) -> Any:
    """Import and return the algorithm class registered under ``name``.

    :param name: registry name or alias
    :raises ZooError: for an unknown name, or when the algorithm's module cannot be imported
    """
    key = canonical_algo(name)
    module_name, class_name = ALGOS[key].split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ZooError(f"algorithm {key!r} is not available: importing {module_name} failed ({error})") from error
    return getattr(module, class_name)


def display_name(name: str) -> str:
    """The table/plot name of an algorithm (``td3bc`` -> ``TD3+BC``); unknown names are upper-cased.

    :param name: registry name or alias
    """
    key = ALIASES.get(name.lower(), name.lower())
    return DISPLAY_NAMES.get(key, name.upper())


def register_rl_zoo3(names: list[str] | None = None) -> dict[str, Any]:
    """Add the package's algorithms to ``rl_zoo3.ALGOS`` so that rl_zoo3's scripts and helpers can load their agents.

    After ``register_rl_zoo3()``, ``rl_zoo3.ALGOS["tap"].load(path)`` (what ``rl_zoo3.enjoy`` does) loads a model saved by
    ``sb3-tap train``; training still goes through ``sb3-tap train`` because rl_zoo3's trainer collects online data.

    :param names: registry names to add (default: all)
    :return: the classes added, by name
    :raises ZooError: when rl_zoo3 is not installed
    """
    try:
        import rl_zoo3
    except ImportError as error:
        raise ZooError(f"rl_zoo3 is not installed ({error}); `pip install rl_zoo3` to use it") from error
    added = {canonical_algo(name): get_algo_class(name) for name in (names or list(ALGOS))}
    # rl_zoo3.ALGOS is the very dict rl_zoo3.utils (and so enjoy / exp_manager) look classes up in.
    rl_zoo3.ALGOS.update(added)
    return added
