"""Search spaces of ``sb3-tap optimize``: the ``search_space:`` section of ``zoo_configs/<algo>.yml``.

::

    search_space:
      learning_rate: {log_uniform: [1e-4, 2e-3]}     # float, sampled on a log scale
      alpha: {uniform: [1.0, 4.0]}                    # float (optional step: {uniform: [0, 1], step: 0.1})
      batch_size: {choice: [64, 128, 256]}            # one of the values (numbers, strings, lists, mappings, null)
      policy_kwargs.net_arch: {choice: [[64, 64], [256, 256]]}   # a dotted key sets one policy_kwargs entry
      policy_delay: {int: [1, 4]}                     # integer (optional step)
      n_layer_like: {log_int: [16, 512]}              # integer on a log scale

Every parameter is checked when the space is loaded: the distribution's name and bounds, and that the algorithm takes
the parameter with values of that type (each bound and each choice goes through the zoo's hyper-parameter checks).
Errors are one line, naming the file, the parameter, what was expected and what was given.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_tap.common.settings import is_integer, is_number
from sb3_tap.zoo.config import (
    SEARCH_SPACE_KEY,
    ZOO_KEYS,
    check_hyperparams,
    check_mapping,
    deep_merge,
    default_config_dir,
    load_yaml,
)
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import canonical_algo, get_algo_class, suggestion

RANGES = ("uniform", "log_uniform", "int", "log_int")
DISTRIBUTIONS = (*RANGES, "choice")
_SHAPE = "{uniform|log_uniform|int|log_int: [low, high]} (optional step: q) or {choice: [values]}"


def _encode(value: Any) -> Any:
    """A choice as Optuna stores it: numbers, strings, booleans and null as they are, anything else as JSON text."""
    return value if value is None or isinstance(value, (bool, int, float, str)) else json.dumps(value)


@dataclass(frozen=True)
class Dimension:
    """One searched hyper-parameter.

    :param name: dotted key (``learning_rate``, ``policy_kwargs.n_embd``)
    :param kind: one of :data:`DISTRIBUTIONS`
    :param low: lower bound of a range
    :param high: upper bound of a range
    :param step: step of a range (None: continuous, or 1 for integers)
    :param choices: values of a ``choice``
    """

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    step: float | None = None
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: Any) -> Any:
        """The value an Optuna trial samples for this parameter.

        :param trial: an ``optuna.Trial``
        """
        if self.kind == "choice":
            encoded = trial.suggest_categorical(self.name, [_encode(choice) for choice in self.choices])
            return self.decode(encoded)
        assert self.low is not None and self.high is not None
        if self.kind in ("int", "log_int"):
            step = int(self.step or 1)
            return trial.suggest_int(self.name, int(self.low), int(self.high), step=step, log=self.kind == "log_int")
        return trial.suggest_float(self.name, self.low, self.high, step=self.step, log=self.kind == "log_uniform")

    def decode(self, stored: Any) -> Any:
        """The hyper-parameter value of a parameter as Optuna stored it (choices come back from JSON text).

        :param stored: ``trial.params[name]``
        """
        if self.kind != "choice":
            return stored
        for choice in self.choices:
            if _encode(choice) == stored:
                return choice
        return stored

    def encode(self, value: Any) -> Any:
        """A hyper-parameter value as Optuna stores it (for ``enqueue_trial``).

        :param value: the value
        """
        return _encode(value) if self.kind == "choice" else value

    def contains(self, value: Any) -> bool:
        """Whether ``value`` is a point of this dimension (so a trial can be enqueued with it).

        :param value: a hyper-parameter value
        """
        if self.kind == "choice":
            return any(_encode(choice) == _encode(value) for choice in self.choices)
        if not is_number(value) or isinstance(value, bool) or not self.low <= value <= self.high:  # type: ignore[operator]
            return False
        if self.kind in ("int", "log_int") and not is_integer(value):
            return False
        if self.step:
            offset = (value - self.low) / self.step  # type: ignore[operator]
            return math.isclose(offset, round(offset), abs_tol=1e-9)
        return True

    def corners(self) -> list[Any]:
        """Values checked against the algorithm: the bounds, or every choice."""
        if self.kind == "choice":
            return list(self.choices)
        if self.kind in ("int", "log_int"):
            return [int(self.low), int(self.high)]  # type: ignore[arg-type]
        return [float(self.low), float(self.high)]  # type: ignore[arg-type]


def nested(name: str, value: Any) -> dict[str, Any]:
    """``{"a": {"b": value}}`` for the dotted ``name`` ``a.b``.

    :param name: dotted key
    :param value: its value
    """
    *parents, leaf = name.split(".")
    update: dict[str, Any] = {leaf: value}
    for parent in reversed(parents):
        update = {parent: update}
    return update


def value_at(hyperparams: dict[str, Any], name: str) -> Any:
    """The value at a dotted key of resolved hyper-parameters (None when absent).

    :param hyperparams: resolved hyper-parameters
    :param name: dotted key
    """
    value: Any = hyperparams
    for part in name.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def parse_dimension(name: Any, spec: Any, where: str) -> Dimension:
    """One entry of ``search_space:``, checked (distribution, bounds), not yet against the algorithm.

    :param name: the parameter (dotted key)
    :param spec: its YAML value
    :param where: ``search_space.<name> of <file>``, for messages
    :raises ZooError: one line, expected against given
    """
    if not isinstance(name, str) or not all(part.isidentifier() for part in name.split(".")):
        raise ZooError(f"{where}: a parameter is a name or a dotted name (policy_kwargs.n_embd), got {name!r}")
    if not isinstance(spec, dict):
        raise ZooError(f"{where}: expected {_SHAPE}, got {spec!r}")
    kinds = [key for key in spec if key != "step"]
    if len(kinds) != 1:
        raise ZooError(f"{where}: expected one distribution of {', '.join(DISTRIBUTIONS)}, got {sorted(map(str, kinds))}")
    kind, values = kinds[0], spec[kinds[0]]
    if kind not in DISTRIBUTIONS:
        raise ZooError(
            f"{where}: unknown distribution {kind!r}{suggestion(str(kind), list(DISTRIBUTIONS))}; "
            f"expected one of {', '.join(DISTRIBUTIONS)}"
        )
    if kind == "choice":
        if "step" in spec:
            raise ZooError(f"{where}: choice takes no step, got step {spec['step']!r}")
        if not isinstance(values, list) or not values:
            raise ZooError(f"{where}: choice must be a non-empty list of values, got {values!r}")
        encoded = [_encode(value) for value in values]
        if len(set(map(repr, encoded))) != len(encoded):
            raise ZooError(f"{where}: choice values must be distinct, got {values!r}")
        return Dimension(name, kind, choices=tuple(values))
    integer = kind in ("int", "log_int")
    number = is_integer if integer else is_number
    what = "integers" if integer else "numbers"
    if not (isinstance(values, list) and len(values) == 2 and all(number(v) and not isinstance(v, bool) for v in values)):
        raise ZooError(f"{where}: {kind} takes [low, high], two {what}, got {values!r}")
    low, high = values
    if not low < high:
        raise ZooError(f"{where}: {kind} bounds must be low < high, got [{low!r}, {high!r}]")
    if kind.startswith("log") and low <= 0:
        raise ZooError(f"{where}: {kind} bounds must be > 0 (a log scale), got [{low!r}, {high!r}]")
    step = spec.get("step")
    if step is not None:
        if kind.startswith("log"):
            raise ZooError(f"{where}: {kind} takes no step (a log scale), got step {step!r}")
        if not (number(step) and not isinstance(step, bool) and 0 < step <= high - low):
            raise ZooError(f"{where}: step must be {'an integer' if integer else 'a number'} in (0, high - low], got {step!r}")
    return Dimension(name, kind, float(low) if not integer else low, float(high) if not integer else high, step)


def parse_search_space(section: Any, source: str) -> list[Dimension]:
    """The ``search_space:`` mapping as dimensions (distributions and bounds checked).

    :param section: the YAML value
    :param source: the file it was read from, for messages
    :raises ZooError: for a malformed section
    """
    where = f"{SEARCH_SPACE_KEY} of {source}"
    entries = check_mapping(section, where)
    if not entries:
        raise ZooError(f"{where} is empty: expected parameter: {_SHAPE} entries")
    dimensions = [parse_dimension(name, spec, f"{SEARCH_SPACE_KEY}.{name} of {source}") for name, spec in entries.items()]
    names = [dimension.name for dimension in dimensions]
    for name in names:
        clash = [other for other in names if other != name and other.startswith(name + ".")]
        if clash:
            raise ZooError(f"{where}: {name} and {clash[0]} both set {clash[0]} (search one of them)")
    return dimensions


def check_against_algorithm(algo: str, dimensions: list[Dimension], base: dict[str, Any], where: str) -> None:
    """Check that the algorithm takes every searched parameter with the values of its bounds / choices.

    :param algo: algorithm name
    :param dimensions: the search space
    :param base: the trials' resolved hyper-parameters without the searched values
    :param where: the file, for messages
    :raises ZooError: naming the first parameter the algorithm does not take, or a value of the wrong type
    """
    cls = get_algo_class(algo)
    for dimension in dimensions:
        label = f"search_space.{dimension.name} of {where}"
        top = dimension.name.split(".", 1)[0]
        if top in ZOO_KEYS:
            raise ZooError(
                f"{label}: {top} is a zoo setting, not a hyper-parameter to search (the budget: -n, --eval-episodes, "
                "--n-evaluations, -params)"
            )
        for value in dimension.corners():
            try:
                check_hyperparams(cls, deep_merge(base, nested(dimension.name, value)))
            except ZooError as error:
                raise ZooError(f"{label}: {error} (with {dimension.name} = {value!r})") from error


def search_space_file(algo: str, config_dir: str | Path | None = None) -> Path:
    """The YAML file holding ``algo``'s search space.

    :param algo: algorithm name
    :param config_dir: folder of the YAML files
    """
    return Path(config_dir or default_config_dir()) / f"{canonical_algo(algo)}.yml"


def load_search_space(algo: str, base: dict[str, Any], config_dir: str | Path | None = None) -> list[Dimension]:
    """The checked search space of ``algo`` (its ``search_space:`` section).

    :param algo: algorithm name
    :param base: the trials' resolved hyper-parameters (for the checks against the algorithm)
    :param config_dir: folder of the YAML files
    :raises ZooError: when the section is missing or malformed
    """
    path = search_space_file(algo, config_dir)
    content = check_mapping(load_yaml(path), str(path))
    if SEARCH_SPACE_KEY not in content:
        raise ZooError(
            f"{path} has no {SEARCH_SPACE_KEY}: section (expected parameter: {_SHAPE} entries; see zoo_configs/README.md)"
        )
    dimensions = parse_search_space(content[SEARCH_SPACE_KEY], str(path))
    check_against_algorithm(algo, dimensions, base, str(path))
    return dimensions


def sampled_hyperparams(dimensions: list[Dimension], values: dict[str, Any]) -> dict[str, Any]:
    """Nested hyper-parameter overrides of one point of the space.

    :param dimensions: the search space
    :param values: ``{dotted name: value}`` (decoded)
    """
    overrides: dict[str, Any] = {}
    for dimension in dimensions:
        if dimension.name in values:
            overrides = deep_merge(overrides, nested(dimension.name, values[dimension.name]))
    return overrides


def decode_params(dimensions: list[Dimension], params: dict[str, Any]) -> dict[str, Any]:
    """``trial.params`` as hyper-parameter values (choices decoded), in the space's order.

    :param dimensions: the search space
    :param params: a trial's stored parameters
    """
    return {d.name: d.decode(params[d.name]) for d in dimensions if d.name in params}
