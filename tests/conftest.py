"""Shared fixtures: a private Minari datasets root and tiny datasets built with Minari's own API.

- ``minari_root`` (session, autouse): ``MINARI_DATASETS_PATH`` points at a temporary folder for the whole session, so
  no test writes into a real datasets root; the previous value is restored afterwards.
- ``make_episodes``: builds episode dicts (the format of ``sb3_tap.collect.write_dataset``) with a scripted policy.
- ``make_dataset``: writes such episodes as a Minari dataset and returns its id (cached per set of arguments).
- ``tiny_dataset_id``: 6 InvertedPendulum-v5 episodes of 30-60 steps, half ending in a termination, half truncated,
  with reference scores.
- ``shared_datasets_path``: the project's shared D4RL-style datasets, with ``MINARI_DATASETS_PATH`` pointing at them
  for the test; skips when they are absent.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from sb3_tap.collect import env_dataset_name, env_spec_of, write_dataset
from sb3_tap.common import precision

SHARED_DATASETS = Path(__file__).resolve().parents[2] / "shared" / "datasets"

# Gains of a PD controller that keeps InvertedPendulum-v5 upright (found by a small search: with them and Gaussian
# noise of std 0.3 the pole stays up for hundreds of steps), so that episode lengths are chosen by the test.
_PENDULUM_GAINS = np.array([1.0, 10.0, 1.0, 1.0])


def _scripted_episode(env: gym.Env, rng: np.random.Generator, length: int, terminate: bool, seed: int) -> dict[str, Any]:
    """One episode: balance (InvertedPendulum) or smoothed random actions; then push to fall if ``terminate``."""
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    balancing = env.spec is not None and env.spec.id.startswith("InvertedPendulum")
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards, terminations, truncations = [obs], [], [], [], []
    smooth = np.zeros(space.shape)
    while True:
        t = len(actions)
        if balancing and not (terminate and t >= length - 5):
            action = _PENDULUM_GAINS @ obs + rng.normal(0.0, 0.3)
        elif balancing:
            action = np.full(space.shape, space.high)  # push the cart hard: the pole falls within a few steps
        else:
            smooth = 0.8 * smooth + 0.2 * rng.uniform(space.low, space.high)
            action = smooth
        action = np.clip(np.reshape(action, space.shape), space.low, space.high).astype(space.dtype)
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(float(reward))
        cut = (not terminate and t + 1 >= length) or t + 1 >= 4 * length
        truncations.append(bool(truncated or cut) and not terminated)
        terminations.append(bool(terminated))
        if terminated or truncations[-1]:
            break
    stacked: Any
    if isinstance(observations[0], dict):
        stacked = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    else:
        stacked = np.stack(observations)
    return {
        "observations": stacked,
        "actions": np.stack(actions),
        "rewards": np.asarray(rewards),
        "terminations": np.asarray(terminations),
        "truncations": np.asarray(truncations),
        "seed": seed,
    }


def scripted_episodes(
    env_id: str = "InvertedPendulum-v5",
    n_episodes: int = 6,
    min_length: int = 30,
    max_length: int = 60,
    seed: int = 0,
    terminate_every: int = 2,
) -> list[dict[str, Any]]:
    """
    Episodes of a scripted policy, for tests.

    :param env_id: environment id.
    :param n_episodes: number of episodes.
    :param min_length: minimum target length.
    :param max_length: maximum target length.
    :param seed: seed of the lengths, the noise and the resets.
    :param terminate_every: every ``terminate_every``-th episode (starting with the second) is driven to a
        termination (on InvertedPendulum the pole is made to fall near its target length; other envs end where they
        end); the others are truncated at their target length. 0: never.
    :return: episode dicts.
    """
    env = gym.make(env_spec_of(env_id))
    rng = np.random.default_rng(seed)
    episodes = []
    for index in range(n_episodes):
        length = int(rng.integers(min_length, max_length + 1))
        terminate = terminate_every > 0 and index % terminate_every == terminate_every - 1
        episodes.append(_scripted_episode(env, rng, length, terminate, seed=seed * 1000 + index))
    env.close()
    return episodes


@pytest.fixture(autouse=True)
def single_torch_thread() -> Iterator[None]:
    """Tiny test models run fastest on one thread, and torch's thread pool degrades badly on a busy 2-core machine.

    Per test, not per session: code under test may set torch's threads itself (``sb3-tap train --threads``, the zoo's
    evaluate), and the next test starts from one thread again."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture
def bfloat16_everywhere(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run ``mixed_precision``'s bfloat16 paths even on a CPU that only emulates bfloat16 (slower there, but the same
    code and the same results): without this, such a CPU trains and plans in float32 (``sb3_tap.common.precision``).
    oneDNN's packed linears stay off where the CPU lacks bfloat16, since oneDNN refuses them there."""
    monkeypatch.setattr(precision, "native_bfloat16", lambda device: True)


@pytest.fixture(scope="session", autouse=True)
def minari_root(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Point ``MINARI_DATASETS_PATH`` at a private temporary folder for the whole test session."""
    root = tmp_path_factory.mktemp("minari_datasets")
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    yield root
    if previous is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = previous


@pytest.fixture(scope="session")
def make_episodes() -> Callable[..., list[dict[str, Any]]]:
    """Factory of scripted episode dicts: ``make_episodes(env_id=..., n_episodes=..., ...)`` (see ``scripted_episodes``)."""
    return scripted_episodes


@pytest.fixture(scope="session")
def make_dataset(minari_root: Path) -> Callable[..., str]:
    """
    Factory writing a tiny Minari dataset and returning its id ``test/ENVNAME/NAME-v0``.

    ``make_dataset(name, n_episodes=6, env_id="InvertedPendulum-v5", min_length=30, max_length=60, seed=0,
    terminate_every=2, ref_scores=True)``. Calls with the same arguments return the cached dataset; reusing a name
    with other arguments is an error.
    """
    made: dict[str, tuple[Any, ...]] = {}

    def factory(
        name: str,
        n_episodes: int = 6,
        env_id: str = "InvertedPendulum-v5",
        min_length: int = 30,
        max_length: int = 60,
        seed: int = 0,
        terminate_every: int = 2,
        ref_scores: bool = True,
    ) -> str:
        dataset_id = f"test/{env_dataset_name(env_id)}/{name}-v0"
        key = (n_episodes, env_id, min_length, max_length, seed, terminate_every, ref_scores)
        if dataset_id in made:
            if made[dataset_id] != key:
                raise ValueError(f"Dataset {dataset_id!r} was already made with other arguments; use another name")
            return dataset_id
        episodes = scripted_episodes(env_id, n_episodes, min_length, max_length, seed, terminate_every)
        returns = [float(np.sum(episode["rewards"])) for episode in episodes]
        write_dataset(
            dataset_id,
            episodes,
            env_id,
            ref_min_score=min(returns) - 1.0 if ref_scores else None,
            ref_max_score=max(returns) + 1.0 if ref_scores else None,
            description=f"tiny test dataset {name}",
        )
        made[dataset_id] = key
        return dataset_id

    return factory


@pytest.fixture(scope="session")
def tiny_dataset_id(make_dataset: Callable[..., str]) -> str:
    """6 InvertedPendulum-v5 episodes of 30-60 steps, alternating truncation / termination, with reference scores."""
    return make_dataset("tiny")


@pytest.fixture
def shared_datasets_path(monkeypatch: pytest.MonkeyPatch) -> Path:
    """The shared datasets root, set as ``MINARI_DATASETS_PATH`` for this test; skips the test when it is absent."""
    if not (SHARED_DATASETS / "sb3tap").is_dir():
        pytest.skip(f"shared datasets not found at {SHARED_DATASETS}")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(SHARED_DATASETS))
    return SHARED_DATASETS
