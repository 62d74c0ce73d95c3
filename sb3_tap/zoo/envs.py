"""Evaluation environments of the zoo: the dataset's env, ``Monitor``, the YAML ``env_wrapper``, vectorised."""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_tap.zoo.errors import ZooError


def _import_wrapper(name: str) -> type:
    module_name, _, class_name = name.rpartition(".")
    if not module_name:
        raise ZooError(f"env_wrapper {name!r} must be a dotted path like sb3_tap.wrappers.NormalizedScoreWrapper")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ZooError(f"env_wrapper {name!r}: cannot import {module_name} ({error})") from error
    if not hasattr(module, class_name):
        raise ZooError(f"env_wrapper {name!r}: {module_name} has no {class_name}")
    return getattr(module, class_name)


def wrapper_specs(spec: Any) -> list[tuple[type, dict[str, Any]]]:
    """Parse the YAML ``env_wrapper`` value into ``(class, kwargs)`` pairs, outermost last.

    Accepted forms (rl-zoo's): ``"module.Class"``, ``{"module.Class": {kwargs}}``, or a list of either.

    :param spec: the ``env_wrapper`` value (None: no wrapper)
    :raises ZooError: for a malformed value or a class that cannot be imported
    """
    if spec is None:
        return []
    items = spec if isinstance(spec, list) else [spec]
    parsed: list[tuple[type, dict[str, Any]]] = []
    for item in items:
        if isinstance(item, str):
            parsed.append((_import_wrapper(item), {}))
        elif isinstance(item, dict) and len(item) == 1:
            ((name, kwargs),) = item.items()
            if kwargs is not None and not isinstance(kwargs, dict):
                raise ZooError(f"env_wrapper {name!r}: its arguments must be a mapping, got {kwargs!r}")
            parsed.append((_import_wrapper(name), dict(kwargs or {})))
        else:
            raise ZooError(f"env_wrapper entries must be 'module.Class' or {{'module.Class': {{kwargs}}}}, got {item!r}")
    return parsed


def make_env_factory(
    dataset_ids: Sequence[str],
    env_wrapper: Any = None,
    make_env: Callable[[], gym.Env] | None = None,
    references: tuple[float, float] | None = None,
) -> Callable[[], gym.Env]:
    """A function making one evaluation env: the dataset's env, ``Monitor``, then the ``env_wrapper`` wrappers.

    Wrappers whose constructor takes ``dataset_ids`` (e.g. :class:`sb3_tap.wrappers.NormalizedScoreWrapper`) receive
    the run's datasets unless the YAML gives them, or ``references`` as ``ref_min_score`` / ``ref_max_score`` when given
    (a model's own references: no dataset needed).

    :param dataset_ids: the run's datasets (the first one's environment is used)
    :param env_wrapper: the YAML ``env_wrapper`` value
    :param make_env: makes the ``Monitor``-wrapped env instead of recovering it from the dataset (e.g. a loaded
        model's ``make_eval_env``, which needs no dataset)
    :param references: ``(ref_min_score, ref_max_score)`` for the wrappers, instead of the datasets' metadata
    """
    from sb3_tap.data import recover_eval_env

    wrappers = wrapper_specs(env_wrapper)

    def make() -> gym.Env:
        env: gym.Env = make_env() if make_env is not None else Monitor(recover_eval_env(list(dataset_ids)))
        for cls, kwargs in wrappers:
            if "dataset_ids" in inspect.signature(cls).parameters and "dataset_ids" not in kwargs:
                has_refs = "ref_min_score" in kwargs or "ref_max_score" in kwargs
                if not has_refs and references is not None:
                    kwargs = {**kwargs, "ref_min_score": references[0], "ref_max_score": references[1]}
                elif not has_refs:
                    kwargs = {**kwargs, "dataset_ids": list(dataset_ids)}
            try:
                env = cls(env, **kwargs)
            except (TypeError, ValueError) as error:
                raise ZooError(f"env_wrapper {cls.__name__}: {error}") from error
        return env

    return make


def make_eval_vec_env(
    dataset_ids: Sequence[str],
    n_envs: int = 1,
    env_wrapper: Any = None,
    seed: int | None = None,
    make_env: Callable[[], gym.Env] | None = None,
    references: tuple[float, float] | None = None,
) -> DummyVecEnv:
    """``n_envs`` evaluation envs in one ``DummyVecEnv`` (the model predicts for all of them in one batched call).

    :param dataset_ids: the run's datasets
    :param n_envs: number of envs
    :param env_wrapper: the YAML ``env_wrapper`` value
    :param seed: seed of the first reset (env i gets ``seed + i``)
    :param make_env: makes each ``Monitor``-wrapped env (default: recovered from the dataset; see
        :func:`make_env_factory`)
    :param references: reference scores for wrappers that take them (see :func:`make_env_factory`)
    """
    if n_envs < 1:
        raise ZooError(f"n_envs must be >= 1, got {n_envs}")
    factory = make_env_factory(dataset_ids, env_wrapper, make_env, references)
    vec_env = DummyVecEnv([factory] * n_envs)
    if seed is not None:
        vec_env.seed(seed)
    return vec_env
