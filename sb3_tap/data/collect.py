"""D4RL-style dataset generation with Stable-Baselines3 SAC, written as Minari datasets.

Protocol (Fu et al. 2020, scaled down), ``python -m sb3_tap.data.collect --env Hopper-v5 --namespace mydata``:

1. Train SAC (stable-baselines3 defaults) online for ``--sac-steps`` steps; every ``--checkpoint-freq`` steps save a
   checkpoint into the work dir and evaluate it (deterministic actions, ``--eval-episodes`` episodes).
2. ``NAMESPACE/ENVNAME/expert-v0``: ``--dataset-steps`` steps of the best checkpoint, stochastic actions (the last
   episode is completed, so slightly more steps).
3. ``NAMESPACE/ENVNAME/medium-v0``: the same with the checkpoint whose evaluation return is closest to
   ``--medium-fraction`` x the expert's.
4. ``NAMESPACE/ENVNAME/medium-replay-v0``: every transition of the SAC replay buffer up to the medium checkpoint
   (random warm-up included); an episode cut by that point ends with a truncation.
5. ``ref_min_score`` = mean return of a uniform random policy, ``ref_max_score`` = mean episode return of the expert
   dataset, so that ``minari.get_normalized_score`` works.

Observations are stored as float32. :func:`write_dataset` is the reusable writer (also used by the tests to build tiny
datasets): it writes into a hidden staging folder first and moves the finished dataset into place, so a failure or an
interrupt never leaves a partial dataset under the final id.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import minari
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from minari import MinariDataset
from minari.data_collector import EpisodeBuffer
from minari.dataset.minari_dataset import parse_dataset_id
from minari.namespace import create_namespace, list_local_namespaces
from minari.storage.datasets_root_dir import get_dataset_path

Policy = Callable[[Any], np.ndarray]
DATASET_NAMES = ("expert", "medium", "medium-replay")


# --------------------------------------------------------------------------------------------------------------------
# Environments and spaces
# --------------------------------------------------------------------------------------------------------------------


def env_spec_of(env: str | EnvSpec) -> EnvSpec:
    """
    The ``EnvSpec`` of an environment id (registering gymnasium_robotics' environments when the id needs them).

    :param env: environment id or spec.
    :return: the spec.
    """
    if isinstance(env, EnvSpec):
        return env
    try:
        return gym.spec(env)
    except gym.error.Error:
        # Maze / Adroit ids live in gymnasium_robotics, which only registers them on request.
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        return gym.spec(env)


def env_dataset_name(env: str | EnvSpec) -> str:
    """
    The ENVNAME part of dataset ids: the environment name, lowercased, without namespace and version.

    :param env: environment id or spec, e.g. ``"Hopper-v5"``.
    :return: e.g. ``"hopper"``.
    """
    env_id = env.id if isinstance(env, EnvSpec) else env
    _, name, _ = gym.envs.registration.parse_env_id(env_id)
    return name.lower()


def float32_space(space: spaces.Space) -> spaces.Space:
    """
    The same space with float Box entries as float32 (datasets store float32 observations).

    :param space: a Box, a Dict / Tuple of them, or any other space (returned unchanged).
    :return: the float32 space.
    """
    if isinstance(space, spaces.Box) and np.issubdtype(space.dtype, np.floating):
        return spaces.Box(low=space.low.astype(np.float32), high=space.high.astype(np.float32), dtype=np.float32)
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: float32_space(sub) for key, sub in space.spaces.items()})
    if isinstance(space, spaces.Tuple):
        return spaces.Tuple([float32_space(sub) for sub in space.spaces])
    return space


def _cast_like(value: Any, space: spaces.Space) -> Any:
    """Cast stacked values (leading time dimension) to the dtypes of ``space``."""
    if isinstance(space, spaces.Dict):
        return {key: _cast_like(value[key], sub) for key, sub in space.spaces.items()}
    if isinstance(space, spaces.Tuple):
        return tuple(_cast_like(v, sub) for v, sub in zip(value, space.spaces, strict=True))
    return np.asarray(value, dtype=space.dtype) if space.dtype is not None else np.asarray(value)


def _stack(values: Sequence[Any]) -> Any:
    """Stack a list of observations (arrays, dicts or tuples of arrays) along a new leading axis."""
    first = values[0]
    if isinstance(first, Mapping):
        return {key: _stack([v[key] for v in values]) for key in first}
    if isinstance(first, tuple):
        return tuple(_stack([v[i] for v in values]) for i in range(len(first)))
    return np.stack([np.asarray(v) for v in values])


def _length(value: Any) -> int:
    if isinstance(value, Mapping):
        return _length(next(iter(value.values())))
    if isinstance(value, tuple):
        return _length(value[0])
    return len(value)


# --------------------------------------------------------------------------------------------------------------------
# Writing datasets
# --------------------------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _datasets_root(path: Path) -> Iterator[None]:
    """Temporarily point Minari at another root (Minari reads the variable on every call). Not thread-safe."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def _episode_buffer(index: int, episode: Mapping[str, Any], observation_space: spaces.Space) -> EpisodeBuffer:
    required = ("observations", "actions", "rewards", "terminations", "truncations")
    missing = [key for key in required if key not in episode]
    if missing:
        raise ValueError(f"Episode {index} is missing {missing} (has {sorted(episode)})")
    rewards = np.asarray(episode["rewards"], dtype=np.float64).reshape(-1)
    n_steps = len(rewards)
    if n_steps == 0:
        raise ValueError(f"Episode {index} has no steps")
    lengths = {
        "observations": (_length(episode["observations"]), n_steps + 1),
        "actions": (_length(episode["actions"]), n_steps),
        "terminations": (len(episode["terminations"]), n_steps),
        "truncations": (len(episode["truncations"]), n_steps),
    }
    for key, (got, expected) in lengths.items():
        if got != expected:
            raise ValueError(f"Episode {index}: {key} has {got} rows, expected {expected} for {n_steps} steps")
    seed = episode.get("seed")
    return EpisodeBuffer(
        seed=None if seed is None else int(seed),
        observations=_cast_like(episode["observations"], observation_space),
        actions=np.asarray(episode["actions"]),
        rewards=rewards,
        terminations=np.asarray(episode["terminations"], dtype=bool).reshape(-1),
        truncations=np.asarray(episode["truncations"], dtype=bool).reshape(-1),
        infos=episode.get("infos"),
    )


def write_dataset(
    dataset_id: str,
    episodes: Sequence[Mapping[str, Any]],
    env: str | EnvSpec,
    *,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    algorithm_name: str = "sb3_tap",
    description: str = "Dataset written by sb3_tap.data.collect.write_dataset",
    overwrite: bool = False,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    eval_env: str | EnvSpec | None = None,
    author: str = "sb3_tap",
    code_permalink: str = "https://github.com/DLR-RM/stable-baselines3",
) -> MinariDataset:
    """
    Write episodes as a Minari dataset with ``minari.create_dataset_from_buffers``, atomically.

    The dataset is written under a hidden staging folder of the datasets root and moved into place only once complete:
    on any failure (KeyboardInterrupt included) the staging folder is deleted and nothing is registered under
    ``dataset_id``; with ``overwrite`` an existing dataset is replaced only after the new one is complete.

    :param dataset_id: Minari id, e.g. ``"mydata/hopper/expert-v0"``.
    :param episodes: one dict per episode with ``observations`` (T+1 rows; an array or a dict of arrays), ``actions``,
        ``rewards``, ``terminations``, ``truncations`` (T rows), optionally ``infos`` (dict of T+1-row arrays) and
        ``seed``.
    :param env: id or spec of the environment that generated the data (recorded so ``recover_environment()`` works).
    :param ref_min_score: reference score of a random policy (for normalised scores); when None but ``ref_max_score``
        is set, Minari estimates it with a random policy.
    :param ref_max_score: reference score of an expert; without it no reference scores are stored.
    :param algorithm_name: recorded in the metadata.
    :param description: recorded in the metadata.
    :param overwrite: replace an existing dataset with this id.
    :param observation_space: dataset observation space; defaults to the environment's, with float Boxes as float32
        (observations are cast to it).
    :param action_space: dataset action space; defaults to the environment's.
    :param eval_env: evaluation environment id / spec, when different from ``env``.
    :param author: recorded in the metadata.
    :param code_permalink: recorded in the metadata.
    :return: the written dataset, loaded from its final location.
    :raises FileExistsError: if the id exists and ``overwrite`` is False.
    """
    parse_dataset_id(dataset_id)  # malformed ids fail here, before anything is written
    if not episodes:
        raise ValueError(f"No episodes to write to dataset {dataset_id!r}")
    env_spec = env_spec_of(env)
    final_path = get_dataset_path(dataset_id)
    if final_path.exists() and not overwrite:
        raise FileExistsError(
            f"Minari dataset {dataset_id!r} already exists at {str(final_path)!r}; pass overwrite=True to replace it"
        )
    if observation_space is None or action_space is None:
        probe = gym.make(env_spec)
        observation_space = observation_space or float32_space(probe.observation_space)
        action_space = action_space or probe.action_space
        probe.close()
    buffers = [_episode_buffer(i, episode, observation_space) for i, episode in enumerate(episodes)]

    root = get_dataset_path()
    token = uuid.uuid4().hex[:12]
    # Hidden folders are skipped by minari.list_local_datasets, so the staging copy is never registered.
    staging = root / f".staging-{token}"
    trash = root / f".replaced-{token}"
    try:
        with _datasets_root(staging), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*is set to None.*")
            minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=env_spec,
                eval_env=eval_env,
                algorithm_name=algorithm_name,
                author=author,
                code_permalink=code_permalink,
                observation_space=observation_space,
                action_space=action_space,
                ref_min_score=ref_min_score,
                ref_max_score=ref_max_score,
                description=description,
            )
        final_path.parent.mkdir(parents=True, exist_ok=True)
        if final_path.exists():
            os.replace(final_path, trash)
        try:
            os.replace(staging / dataset_id, final_path)
        except BaseException:
            if trash.exists() and not final_path.exists():
                os.replace(trash, final_path)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(trash, ignore_errors=True)
    namespace = parse_dataset_id(dataset_id)[0]
    if namespace is not None and namespace not in list_local_namespaces():
        create_namespace(namespace)
    return minari.load_dataset(dataset_id)


# --------------------------------------------------------------------------------------------------------------------
# Collecting episodes
# --------------------------------------------------------------------------------------------------------------------


def collect_episodes(
    env: gym.Env,
    policy: Policy,
    *,
    n_steps: int | None = None,
    n_episodes: int | None = None,
    max_episode_steps: int | Callable[[int], int] | None = None,
    seed: int | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """
    Roll out a policy and record whole episodes in the format :func:`write_dataset` takes.

    Collection stops after ``n_episodes`` episodes, or at the end of the episode during which ``n_steps`` steps were
    reached (episodes are completed rather than cut).

    :param env: the environment (not vectorised).
    :param policy: maps an observation to an action.
    :param n_steps: number of steps to collect (at least).
    :param n_episodes: number of episodes to collect.
    :param max_episode_steps: cut episodes after this many steps, marking a truncation (an int, or a function of the
        episode index); the env's own time limit still applies.
    :param seed: reset seed of the first episode; episode ``i`` is reset with ``seed + i`` (recorded as its seed).
    :param progress: show a tqdm progress bar.
    :return: the episodes.
    """
    if n_steps is None and n_episodes is None:
        raise ValueError("Give n_steps and/or n_episodes")
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_steps if n_steps is not None else n_episodes, unit="step" if n_steps is not None else "ep")
    episodes: list[dict[str, Any]] = []
    total = 0
    try:
        while (n_episodes is None or len(episodes) < n_episodes) and (n_steps is None or total < n_steps):
            index = len(episodes)
            episode_seed = None if seed is None else seed + index
            limit = max_episode_steps(index) if callable(max_episode_steps) else max_episode_steps
            obs, _ = env.reset(seed=episode_seed)
            observations, actions, rewards, terminations, truncations = [obs], [], [], [], []
            while True:
                action = np.asarray(policy(obs))
                obs, reward, terminated, truncated, _ = env.step(action)
                observations.append(obs)
                actions.append(action)
                rewards.append(float(reward))
                truncated = bool(truncated) or (limit is not None and len(rewards) >= limit and not terminated)
                terminations.append(bool(terminated))
                truncations.append(truncated)
                if bar is not None and n_steps is not None:
                    bar.update(1)
                if terminated or truncated:
                    break
            total += len(rewards)
            episode: dict[str, Any] = {
                "observations": _stack(observations),
                "actions": np.stack(actions),
                "rewards": np.asarray(rewards, dtype=np.float64),
                "terminations": np.asarray(terminations, dtype=bool),
                "truncations": np.asarray(truncations, dtype=bool),
            }
            if episode_seed is not None:
                episode["seed"] = episode_seed
            episodes.append(episode)
            if bar is not None and n_steps is None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return episodes


def random_policy_score(env: gym.Env, n_episodes: int, seed: int = 0) -> float:
    """
    Mean return of a uniform random policy (the ``ref_min_score`` of D4RL).

    :param env: the environment.
    :param n_episodes: number of episodes.
    :param seed: seed of the resets and of the action sampling.
    :return: the mean undiscounted return.
    """
    env.action_space.seed(seed)
    episodes = collect_episodes(env, lambda _: env.action_space.sample(), n_episodes=n_episodes, seed=seed)
    return float(np.mean([episode["rewards"].sum() for episode in episodes]))


def _index_observations(observations: Any, index: Any) -> Any:
    if isinstance(observations, Mapping):
        return {key: _index_observations(value, index) for key, value in observations.items()}
    return observations[index]


def _concat_observations(first: Any, last: Any) -> Any:
    if isinstance(first, Mapping):
        return {key: _concat_observations(first[key], last[key]) for key in first}
    return np.concatenate([first, last[None]])


def replay_buffer_episodes(replay_buffer: Any, n_steps: int, action_space: spaces.Box) -> list[dict[str, Any]]:
    """
    Split the first ``n_steps`` transitions of an SB3 (Dict)ReplayBuffer with one env into episodes.

    An episode still running at ``n_steps`` ends with a truncation. SB3 stores actions rescaled to [-1, 1] for Box
    spaces, so they are mapped back to the environment's bounds.

    :param replay_buffer: the buffer (must not have wrapped around before ``n_steps``).
    :param n_steps: number of transitions to use, from the start of training.
    :param action_space: the environment's action space.
    :return: the episodes.
    """
    if replay_buffer.full or replay_buffer.pos < n_steps:
        raise ValueError(f"The replay buffer does not hold the first {n_steps} transitions in order")
    if replay_buffer.n_envs != 1:
        raise ValueError("Only single-env replay buffers can be split into episodes")
    dones = replay_buffer.dones[:n_steps, 0] > 0.5
    timeouts = replay_buffer.timeouts[:n_steps, 0] > 0.5
    observations = _index_observations(replay_buffer.observations, (slice(0, n_steps), 0))
    next_observations = _index_observations(replay_buffer.next_observations, (slice(0, n_steps), 0))
    scaled = replay_buffer.actions[:n_steps, 0].reshape(n_steps, -1).astype(np.float64)
    low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
    actions = (low + 0.5 * (scaled + 1.0) * (high - low)).astype(action_space.dtype).reshape((n_steps, *action_space.shape))
    rewards = replay_buffer.rewards[:n_steps, 0].astype(np.float64)

    ends = np.flatnonzero(dones) + 1
    if len(ends) == 0 or ends[-1] != n_steps:
        ends = np.append(ends, n_steps)
    starts = np.concatenate([[0], ends[:-1]])
    episodes = []
    for start, end in zip(starts, ends, strict=True):
        truncations = timeouts[start:end].copy()
        terminations = dones[start:end] & ~timeouts[start:end]
        if not (terminations[-1] or truncations[-1]):
            truncations[-1] = True  # cut by the end of the prefix
        episodes.append(
            {
                "observations": _concat_observations(
                    _index_observations(observations, slice(start, end)), _index_observations(next_observations, end - 1)
                ),
                "actions": actions[start:end],
                "rewards": rewards[start:end],
                "terminations": terminations,
                "truncations": truncations,
            }
        )
    return episodes


# --------------------------------------------------------------------------------------------------------------------
# The SAC pipeline
# --------------------------------------------------------------------------------------------------------------------


@dataclass
class Checkpoint:
    """
    One evaluated SAC checkpoint.

    :param step: environment steps at the checkpoint.
    :param path: saved model.
    :param mean_return: mean evaluation return (deterministic actions).
    :param std_return: std of the evaluation returns.
    """

    step: int
    path: str
    mean_return: float
    std_return: float


def _checkpoint_callback(eval_env: gym.Env, checkpoint_freq: int, eval_episodes: int, save_dir: Path, verbose: int) -> Any:
    # Imported here so that loading datasets does not pay for importing stable-baselines3.
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    class CheckpointEvalCallback(BaseCallback):
        """Save and evaluate the model every ``checkpoint_freq`` steps and at the end of training."""

        def __init__(self) -> None:
            super().__init__(verbose)
            self.checkpoints: list[Checkpoint] = []

        def _checkpoint(self) -> None:
            path = save_dir / f"sac_{self.num_timesteps}_steps.zip"
            self.model.save(path)
            mean, std = evaluate_policy(self.model, eval_env, n_eval_episodes=eval_episodes, deterministic=True, warn=False)
            assert isinstance(mean, float) and isinstance(std, float)
            self.checkpoints.append(Checkpoint(int(self.num_timesteps), str(path), mean, std))
            if self.verbose:
                print(f"step {self.num_timesteps}: eval return {mean:.1f} +- {std:.1f}")

        def _on_step(self) -> bool:
            if self.num_timesteps % checkpoint_freq == 0:
                self._checkpoint()
            return True

        def _on_training_end(self) -> None:
            if not self.checkpoints or self.checkpoints[-1].step != self.num_timesteps:
                self._checkpoint()

    return CheckpointEvalCallback()


def choose_checkpoints(
    checkpoints: Sequence[Checkpoint], medium_fraction: float, baseline: float = 0.0
) -> tuple[Checkpoint, Checkpoint]:
    """
    Pick the expert (best evaluation return) and medium checkpoints.

    The medium checkpoint's return is the closest to ``baseline + medium_fraction * (expert - baseline)``; with the
    default baseline 0 that is ``medium_fraction`` x the expert's return, as in D4RL. It is a different checkpoint
    from the expert whenever there are at least two.

    :param checkpoints: evaluated checkpoints.
    :param medium_fraction: target fraction of the expert's return.
    :param baseline: return counted as 0 % (use the random policy's for environments with negative returns).
    :return: ``(expert, medium)``.
    """
    if not checkpoints:
        raise ValueError("No checkpoints to choose from")
    expert = max(checkpoints, key=lambda c: c.mean_return)
    target = baseline + medium_fraction * (expert.mean_return - baseline)
    candidates = [c for c in checkpoints if c is not expert] or [expert]
    medium = min(candidates, key=lambda c: (abs(c.mean_return - target), c.step))
    return expert, medium


def generate_datasets(
    env_id: str,
    namespace: str,
    sac_steps: int,
    *,
    checkpoint_freq: int = 10_000,
    eval_episodes: int = 5,
    dataset_steps: int = 200_000,
    medium_fraction: float = 0.4,
    medium_baseline: str = "zero",
    learning_starts: int = 100,
    random_episodes: int = 100,
    work_dir: str | Path | None = None,
    datasets: Sequence[str] = DATASET_NAMES,
    seed: int = 0,
    overwrite: bool = False,
    progress_bar: bool = True,
    device: str = "auto",
    verbose: int = 1,
    sac_kwargs: dict[str, Any] | None = None,
) -> dict[str, MinariDataset]:
    """
    Train SAC and write the D4RL-style datasets ``NAMESPACE/ENVNAME/{expert,medium,medium-replay}-v0``.

    :param env_id: Gymnasium environment id, e.g. ``"Hopper-v5"``.
    :param namespace: Minari namespace of the datasets.
    :param sac_steps: SAC training steps.
    :param checkpoint_freq: save and evaluate a checkpoint every this many steps.
    :param eval_episodes: evaluation episodes per checkpoint.
    :param dataset_steps: steps of the expert and medium datasets (the last episode is completed).
    :param medium_fraction: the medium checkpoint's evaluation return is the closest to this fraction of the expert's.
    :param medium_baseline: ``"zero"`` (fraction of the raw return, D4RL) or ``"random"`` (fraction of the way from
        the random policy's return to the expert's: use it when returns are negative).
    :param learning_starts: SAC ``learning_starts`` (random warm-up steps).
    :param random_episodes: episodes of the uniform random policy for ``ref_min_score``.
    :param work_dir: folder for checkpoints and the summary (default ``runs/collect/NAMESPACE/ENVNAME``).
    :param datasets: which of ``expert``, ``medium``, ``medium-replay`` to write.
    :param seed: seed of SAC, the environments and the rollouts.
    :param overwrite: replace existing datasets.
    :param progress_bar: show progress bars.
    :param device: torch device of SAC.
    :param verbose: 1 prints progress messages.
    :param sac_kwargs: other SAC keyword arguments (the defaults are SB3's).
    :return: the written datasets by name.
    """
    from stable_baselines3 import SAC
    from stable_baselines3.common.utils import set_random_seed

    unknown = set(datasets) - set(DATASET_NAMES)
    if unknown:
        raise ValueError(f"Unknown dataset names {sorted(unknown)}; expected some of {list(DATASET_NAMES)}")
    if medium_baseline not in ("zero", "random"):
        raise ValueError(f"medium_baseline must be 'zero' or 'random', got {medium_baseline!r}")
    spec = env_spec_of(env_id)
    env_name = env_dataset_name(spec)
    ids = {name: f"{namespace}/{env_name}/{name}-v0" for name in datasets}
    existing = [dataset_id for dataset_id in ids.values() if get_dataset_path(dataset_id).exists()]
    if existing and not overwrite:
        # Checked before training so that a long run does not fail at the very end.
        raise FileExistsError(f"Datasets {existing} already exist; pass overwrite=True (--overwrite) to replace them")
    work = Path(work_dir) if work_dir is not None else Path("runs") / "collect" / namespace / env_name
    (work / "checkpoints").mkdir(parents=True, exist_ok=True)

    set_random_seed(seed)
    env = gym.make(spec)
    eval_env = gym.make(spec)
    eval_env.reset(seed=seed + 10_000)
    policy_name = "MultiInputPolicy" if isinstance(env.observation_space, spaces.Dict) else "MlpPolicy"
    kwargs = dict(sac_kwargs or {})
    # The medium-replay dataset needs every transition in order, so the buffer must not wrap around.
    # One more than the steps: a buffer filled to exactly its size wraps (pos back to 0, full), and the first
    # sac_steps transitions could then no longer be told apart from a buffer that has overwritten them.
    kwargs["buffer_size"] = max(int(kwargs.get("buffer_size", 1_000_000)), sac_steps + 1)
    model = SAC(policy_name, env, learning_starts=learning_starts, seed=seed, device=device, verbose=0, **kwargs)
    callback = _checkpoint_callback(eval_env, checkpoint_freq, eval_episodes, work / "checkpoints", verbose)
    model.learn(total_timesteps=sac_steps, callback=callback, progress_bar=progress_bar)
    checkpoints: list[Checkpoint] = callback.checkpoints

    if verbose:
        print(f"Random policy return over {random_episodes} episodes ...")
    ref_min_score = random_policy_score(gym.make(spec), random_episodes, seed=seed + 20_000)
    baseline = ref_min_score if medium_baseline == "random" else 0.0
    expert, medium = choose_checkpoints(checkpoints, medium_fraction, baseline)
    if verbose:
        print(
            f"expert: step {expert.step} (eval {expert.mean_return:.1f}); medium: step {medium.step} "
            f"(eval {medium.mean_return:.1f}); random: {ref_min_score:.1f}"
        )

    def rollout(checkpoint: Checkpoint, seed_offset: int) -> list[dict[str, Any]]:
        agent = SAC.load(checkpoint.path, device=device)
        rollout_env = gym.make(spec)
        rollout_env.action_space.seed(seed + seed_offset)

        def act(obs: Any) -> np.ndarray:
            return agent.predict(obs, deterministic=False)[0]

        return collect_episodes(rollout_env, act, n_steps=dataset_steps, seed=seed + seed_offset, progress=progress_bar)

    # The expert data defines ref_max_score, so it is collected even when only the other datasets are written.
    expert_episodes = rollout(expert, 30_000)
    ref_max_score = float(np.mean([episode["rewards"].sum() for episode in expert_episodes]))
    source = f"SAC {sac_steps} steps, expert checkpoint step {expert.step}, medium checkpoint step {medium.step}"

    def write(name: str, episodes: list[dict[str, Any]], what: str) -> None:
        written[name] = write_dataset(
            ids[name],
            episodes,
            spec,
            ref_min_score=ref_min_score,
            ref_max_score=ref_max_score,
            algorithm_name="SAC (stable-baselines3)",
            description=f"D4RL-style '{name}' dataset for {spec.id}: {what} ({source}).",
            overwrite=overwrite,
        )

    written: dict[str, MinariDataset] = {}
    if "expert" in ids:
        write("expert", expert_episodes, f"{dataset_steps} steps of the best checkpoint, stochastic actions")
    if "medium" in ids:
        write("medium", rollout(medium, 40_000), f"{dataset_steps} steps of the medium checkpoint, stochastic actions")
    if "medium-replay" in ids:
        assert isinstance(env.action_space, spaces.Box)
        episodes = replay_buffer_episodes(model.replay_buffer, medium.step, env.action_space)
        write("medium-replay", episodes, "the SAC replay buffer up to the medium checkpoint")
    summary = {
        "env": spec.id,
        "datasets": {name: dataset.spec.dataset_id for name, dataset in written.items()},
        "checkpoints": [asdict(c) for c in checkpoints],
        "expert_step": expert.step,
        "medium_step": medium.step,
        "ref_min_score": ref_min_score,
        "ref_max_score": ref_max_score,
    }
    (work / "summary.json").write_text(json.dumps(summary, indent=2))
    if verbose:
        for dataset in written.values():
            print(f"wrote {dataset.spec.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps")
    return written


def main(argv: Sequence[str] | None = None) -> None:
    """
    Command line entry point.

    :param argv: arguments (default: ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--env", required=True, help="Gymnasium environment id, e.g. Hopper-v5")
    parser.add_argument("--namespace", required=True, help="Minari namespace of the datasets")
    parser.add_argument("--sac-steps", type=int, required=True, help="SAC training steps")
    parser.add_argument("--checkpoint-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--dataset-steps", type=int, default=200_000)
    parser.add_argument("--medium-fraction", type=float, default=0.4)
    parser.add_argument("--medium-baseline", choices=("zero", "random"), default="zero")
    parser.add_argument("--learning-starts", type=int, default=100)
    parser.add_argument("--random-episodes", type=int, default=100)
    parser.add_argument("--work-dir", default=None, help="checkpoints and summary (default runs/collect/NAMESPACE/ENVNAME)")
    parser.add_argument("--datasets", nargs="+", choices=DATASET_NAMES, default=list(DATASET_NAMES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    generate_datasets(
        args.env,
        args.namespace,
        args.sac_steps,
        checkpoint_freq=args.checkpoint_freq,
        eval_episodes=args.eval_episodes,
        dataset_steps=args.dataset_steps,
        medium_fraction=args.medium_fraction,
        medium_baseline=args.medium_baseline,
        learning_starts=args.learning_starts,
        random_episodes=args.random_episodes,
        work_dir=args.work_dir,
        datasets=args.datasets,
        seed=args.seed,
        overwrite=args.overwrite,
        progress_bar=not args.no_progress,
        device=args.device,
    )


if __name__ == "__main__":
    main()
