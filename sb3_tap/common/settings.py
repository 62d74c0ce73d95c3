"""Changing the fields of a settings dataclass by name, with an error that names the known fields."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import fields, is_dataclass, replace
from typing import Any, TypeVar

SettingsT = TypeVar("SettingsT")


def replace_settings(settings: SettingsT, changes: Mapping[str, Any], what: str, also: Sequence[str] = ()) -> SettingsT:
    """A copy of the dataclass ``settings`` with ``changes`` applied (the original is left as it was).

    :param settings: a dataclass instance
    :param changes: field name -> new value
    :param what: what the settings are, for the error message (e.g. "planning")
    :param also: further names the caller handles itself (listed as valid in the error message, not applied here)
    :raises ValueError: for a name that is neither a field nor in ``also``
    """
    if not is_dataclass(settings) or isinstance(settings, type):
        raise TypeError(f"expected a dataclass instance, got {type(settings).__name__}")
    known = [field.name for field in fields(settings)]
    unknown = sorted(set(changes) - set(known) - set(also))
    if unknown:
        raise ValueError(f"unknown {what} setting(s) {', '.join(unknown)}; expected some of: {', '.join([*known, *also])}")
    return replace(settings, **{name: value for name, value in changes.items() if name in known})
