"""The goal-reaching ant of the AntMaze datasets: a skill env (:class:`AntGoalEnv`) and its SAC training
(:func:`train_goal_policy`), resumable from its checkpoints.

The AntMaze collector (:mod:`sb3_tap.collect.antmaze`) steers this policy with the waypoints of the maze planner:
the next waypoint is its target. Long training (resumable: run the same command again after an interruption and it
continues from the last checkpoint, replay buffer included)::

    sb3-tap collect antmaze-policy --steps 1000000 --work-dir runs/collect/ant_goal --seed 0
    # then commit the policy (about 2 MB) with its log (success rate against steps):
    cp runs/collect/ant_goal/goal_policy.zip benchmarks/models/ant_goal_sac.zip
    cp runs/collect/ant_goal/progress.csv benchmarks/models/ant_goal_sac_progress.csv

Speed, measured on this project's machine (2 cores, both busy with two other training jobs; one torch thread, CPU):
27.5 environment steps per second (one SAC update each) with the default ``[256, 256]`` networks once learning
starts (3000 steps after a 1000-step warm-up; the warm-up itself runs at ~1200 steps/s), so 1M steps take about 10
hours and six hours about 600k steps; the ``[256] * 4`` networks of Minari's script ran at 14.9 steps/s (1M steps:
~19 hours). The checkpoints' evaluations (50 episodes of at most 300 steps every 50k steps) add ~1 %.

What Minari did (``Farama-Foundation/minari-dataset-generation-scripts``, ``scripts/antmaze/train_ant.py`` and
``reach_goal_ant.py``), and what this module keeps:

- **env**: gymnasium's ant on an empty floor with a target drawn uniformly in a disc of radius 10 m around the
  origin, the observation the ant's own (position excluded) plus the target's offset *in the world frame*, reward
  dense / sparse on the distance (the training run's version scales a forward-progress reward by 10), the episode
  ending within 0.2 m of the target, 1000-step episodes. **Here** the ant is AntMaze's own (gymnasium-robotics'
  ``AntMazeEnv`` v5 on a maze map without walls: the same body, the same 105-dim ``observation`` with its contact
  forces, as ``AntMaze_*-v5``), its heading drawn at random at each reset, the target ``U[0.5, 6]`` m away in a
  uniform direction (maze cells are 4 m wide: consecutive waypoints are 4 m apart, the first one up to ~6 m), its
  offset *rotated into the ant's heading frame* (so the skill does not depend on where the ant faces), reward = the
  speed toward the target (``(d_before - d_after) / dt``, m/s) + 10 on reaching it; the episode ends on reaching it
  (within 0.45 m, AntMaze's goal radius and Minari's waypoint threshold), after 300 steps (15 s), or when the ant has
  flipped (its torso's up axis below the horizontal).
- **SAC**: Minari trained 30M steps with 16 envs, ``net_arch=[256] * 4``, ``gamma=0.991``, ``tau=0.03``,
  ``ent_coef="auto_0.1"``, ``learning_starts=10_000``, batch 256, lr 3e-4, extra ``N(0, 0.1)`` action noise, a
  checkpoint (model and replay buffer) every 1M steps. **Here** one env on a CPU: SB3's SAC defaults
  (``[256, 256]``, gamma 0.99, tau 0.005, ``ent_coef="auto"``), ``learning_starts=10_000``, a checkpoint every 50k
  steps (``--checkpoint-freq``).

Work directory (``--work-dir``)::

    config.json                          the run's settings; a resumed run must have the same ones (--steps may grow)
    checkpoints/goal_sac_<N>_steps.zip   every checkpoint's model (without replay buffer)
    replay_buffer_<N>_steps.pkl          the replay buffer of the newest checkpoint only
    progress.json, progress.csv          one row per checkpoint: steps, the training episodes' success and flip
                                         rates since the previous row, the deterministic evaluation's (fixed seeded
                                         targets, --eval-episodes), wall time, steps per second
    goal_policy.zip                      the final model, for ``sb3-tap collect maze --env AntMaze_UMaze-v5 --policy``

A resumed run restarts the episode that was running and reseeds SB3 with ``seed + steps``, so it is not the
bit-for-bit continuation of an uninterrupted run; its steps, replay buffer and optimiser states are.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_tap.collect.rollouts import collect_episodes

#: a map without walls (7 x 7 cells of 4 m): the ant starts in the centre cell, its targets are within 6.5 m
OPEN_MAP: list[list[int | str]] = [[0] * 7 for _ in range(7)]
START_CELL = (3, 3)

#: AntMaze's ``observation``: torso height, orientation (quaternion w, x, y, z), 8 joint angles, 14 velocities and
#: 78 contact forces
ANT_OBS_DIM = 105
#: the skill's observation: the ant's + the target's offset in the ant's heading frame
GOAL_OBS_DIM = ANT_OBS_DIM + 2

REACH_RADIUS = 0.45
REACH_BONUS = 10.0
TARGET_DISTANCE = (0.5, 6.0)
MAX_EPISODE_STEPS = 300

#: SAC's settings (SB3's defaults but for ``learning_starts``); the keys ``sb3-tap collect antmaze-policy`` sets
SAC_DEFAULTS: dict[str, Any] = {
    "learning_rate": 3e-4,
    "buffer_size": 1_000_000,
    "learning_starts": 10_000,
    "batch_size": 256,
    "tau": 0.005,
    "gamma": 0.99,
    "train_freq": 1,
    "gradient_steps": 1,
    "ent_coef": "auto",
    "net_arch": [256, 256],
}
DEFAULT_STEPS = 1_000_000
DEFAULT_CHECKPOINT_FREQ = 50_000
DEFAULT_EVAL_EPISODES = 50
#: reset seeds of the evaluation episodes (the same targets at every checkpoint): ``seed + EVAL_SEED_OFFSET + i``
EVAL_SEED_OFFSET = 10_000
POLICY_FILE = "goal_policy.zip"


def heading(ant_observation: np.ndarray) -> float:
    """
    The ant's heading: the yaw of its torso, from the quaternion ``(w, x, y, z)`` at ``observation[1:5]``.

    :param ant_observation: AntMaze's ``observation`` (105 values)
    :return: the yaw in radians, in (-pi, pi]
    """
    w, x, y, z = (float(v) for v in ant_observation[1:5])
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def up_z(ant_observation: np.ndarray) -> float:
    """
    The vertical component of the torso's up axis: 1 upright, 0 on its side, -1 upside down.

    :param ant_observation: AntMaze's ``observation``
    """
    _, x, y, _ = (float(v) for v in ant_observation[1:5])
    return 1.0 - 2.0 * (x * x + y * y)


def goal_observation(ant_observation: np.ndarray, position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """
    The skill's observation: the ant's own observation, then the target's offset rotated into the ant's heading frame
    (x ahead of the torso, y to its left).

    :param ant_observation: AntMaze's ``observation`` (105 values)
    :param position: the ant's ``(x, y)`` (AntMaze's ``achieved_goal``)
    :param target: the target's ``(x, y)``
    :return: float32 array of 107 values
    :raises ValueError: for an observation of another size
    """
    ant_observation = np.asarray(ant_observation)
    if ant_observation.shape != (ANT_OBS_DIM,):
        raise ValueError(
            f"Expected AntMaze's {ANT_OBS_DIM}-value ant observation (the v5 ant), got shape {ant_observation.shape}"
        )
    dx, dy = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    yaw = heading(ant_observation)
    cos, sin = math.cos(yaw), math.sin(yaw)
    offset = np.array([cos * dx + sin * dy, -sin * dx + cos * dy])
    return np.concatenate([ant_observation, offset]).astype(np.float32)


def yaw_quaternion(yaw: float) -> np.ndarray:
    """The quaternion ``(w, x, y, z)`` of a rotation by ``yaw`` about the vertical axis.

    :param yaw: the angle in radians
    """
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


class AntGoalEnv(gym.Env):
    """
    The goal-reaching skill of AntMaze's ant: walk to a target a few metres away (the module docstring has the
    protocol).

    Observation: :func:`goal_observation` (107 float32 values). Reward: the speed toward the target,
    ``(d_before - d_after) / dt`` in m/s, plus ``reach_bonus`` on the step that reaches it. The episode terminates on
    reaching the target (within ``reach_radius``) or when the ant has flipped (:func:`up_z` below 0), and is
    truncated after ``max_episode_steps``. Step infos: ``success`` (reached), ``flipped``, ``distance``.

    Reset options (for tests and for fixed evaluations): ``yaw`` (the ant's starting heading; default drawn
    uniformly) and ``target_offset`` (the target's ``(dx, dy)`` from the ant, in the world frame; default drawn at
    ``U[target_distance]`` in a uniform direction).

    :param reach_radius: distance at which the target counts as reached
    :param reach_bonus: the reward of reaching it
    :param target_distance: ``(min, max)`` distance of the targets drawn
    :param max_episode_steps: the time limit
    :param render_mode: gymnasium's (passed to the ant)
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 20}

    def __init__(
        self,
        reach_radius: float = REACH_RADIUS,
        reach_bonus: float = REACH_BONUS,
        target_distance: tuple[float, float] = TARGET_DISTANCE,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        render_mode: str | None = None,
    ) -> None:
        low, high = (float(v) for v in target_distance)
        if not 0.0 < low <= high:
            raise ValueError(f"Expected target distances 0 < min <= max, got {target_distance}")
        if reach_radius <= 0:
            raise ValueError(f"Expected a positive reach_radius, got {reach_radius}")
        if isinstance(max_episode_steps, bool) or int(max_episode_steps) != max_episode_steps or max_episode_steps <= 0:
            raise ValueError(f"Expected a positive integer max_episode_steps, got {max_episode_steps!r}")
        from gymnasium_robotics.envs.maze.ant_maze_v5 import AntMazeEnv

        self.reach_radius = float(reach_radius)
        self.reach_bonus = float(reach_bonus)
        self.target_distance = (low, high)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        #: the AntMaze env the ant lives in (its own goal is not used)
        self.ant = AntMazeEnv(maze_map=OPEN_MAP, continuing_task=True, reset_target=False, render_mode=render_mode)
        self.action_space = self.ant.action_space
        self.observation_space = spaces.Box(-np.inf, np.inf, (GOAL_OBS_DIM,), np.float32)
        self.dt = float(self.ant.ant_env.dt)
        self.target = np.zeros(2)
        self._distance = 0.0
        self._steps = 0

    def _observation(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        return goal_observation(obs["observation"], obs["achieved_goal"], self.target)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """
        A new episode: the ant in the centre cell (AntMaze's position noise) with a heading and a target drawn.

        :param seed: the seed of the env's generator (the ant's reset too)
        :param options: ``yaw`` and / or ``target_offset`` (class docstring)
        :return: the observation and the info (``distance``)
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"yaw", "target_offset"}
        if unknown:
            raise ValueError(f"Unknown reset options {sorted(unknown)}: expected some of ['target_offset', 'yaw']")
        ant_seed = int(self.np_random.integers(2**31))
        yaw = float(options["yaw"]) if "yaw" in options else float(self.np_random.uniform(-math.pi, math.pi))
        self.ant.ant_env.init_qpos[3:7] = yaw_quaternion(yaw)
        obs, _ = self.ant.reset(seed=ant_seed, options={"reset_cell": np.array(START_CELL), "goal_cell": np.array((0, 0))})
        if "target_offset" in options:
            offset = np.asarray(options["target_offset"], dtype=np.float64).reshape(2)
        else:
            angle = self.np_random.uniform(-math.pi, math.pi)
            offset = self.np_random.uniform(*self.target_distance) * np.array([math.cos(angle), math.sin(angle)])
        self.target = np.asarray(obs["achieved_goal"], dtype=np.float64) + offset
        self.ant.goal = self.target.copy()  # the AntMaze target site shows it in renders
        self.ant.update_target_site_pos()
        self._distance = float(np.linalg.norm(offset))
        self._steps = 0
        return self._observation(obs), {"distance": self._distance}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """
        One step of the ant toward its target.

        :param action: the ant's 8 torques, in [-1, 1]
        :return: observation, reward, terminated (reached or flipped), truncated (time limit), info
        """
        obs, _, _, _, _ = self.ant.step(action)
        distance = float(np.linalg.norm(self.target - obs["achieved_goal"]))
        reached = distance <= self.reach_radius
        flipped = up_z(obs["observation"]) < 0.0
        reward = (self._distance - distance) / self.dt + (self.reach_bonus if reached else 0.0)
        self._distance = distance
        self._steps += 1
        terminated = reached or flipped
        truncated = not terminated and self._steps >= self.max_episode_steps
        return (
            self._observation(obs),
            reward,
            terminated,
            truncated,
            {"success": reached, "flipped": flipped, "distance": distance},
        )

    def render(self) -> Any:
        """The ant's render (``render_mode`` of the constructor)."""
        return self.ant.render()

    def close(self) -> None:
        """Close the ant's env."""
        self.ant.close()


@dataclass(frozen=True)
class GoalRunConfig:
    """The settings of a goal-policy training run (a resumed run must have the same ones; ``steps`` may grow).

    :param seed: seed of SAC, of the training env and (offset) of the evaluation targets
    :param checkpoint_freq: steps between checkpoints (model, replay buffer, evaluation, progress row)
    :param eval_episodes: deterministic evaluation episodes per checkpoint
    :param sac: SAC's settings (:data:`SAC_DEFAULTS` and what overrides them)
    :param env: :class:`AntGoalEnv`'s keyword arguments
    """

    seed: int
    checkpoint_freq: int
    eval_episodes: int
    sac: dict[str, Any]
    env: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """For ``config.json`` (lists, not tuples, so that a reloaded file compares equal)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


@dataclass
class GoalTraining:
    """What :func:`train_goal_policy` did.

    :param model: the trained SAC model
    :param rows: the progress rows of the whole run (resumed sessions included), one per checkpoint
    :param resumed_from: the checkpoint's steps this session started from (0: a new run)
    :param policy_path: the final model (``WORK/goal_policy.zip``)
    """

    model: SAC
    rows: list[dict[str, Any]]
    resumed_from: int
    policy_path: Path


def _write_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` then rename to ``path``, so that an interruption never leaves a half-written file (the temporary
    name ends in ``.tmp``: SB3's savers add no ``.zip`` / ``.pkl`` suffix to a name that has one)."""
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


def _checkpoint_path(work: Path, steps: int) -> Path:
    return work / "checkpoints" / f"goal_sac_{steps}_steps.zip"


def _buffer_path(work: Path, steps: int) -> Path:
    return work / f"replay_buffer_{steps}_steps.pkl"


def latest_checkpoint(work_dir: str | Path) -> int | None:
    """
    The steps of the newest checkpoint of a run that can be resumed: its model and its replay buffer both written.

    :param work_dir: the run's work directory
    :return: the steps, or None when there is none
    """
    work = Path(work_dir)
    steps = []
    for path in work.glob("replay_buffer_*_steps.pkl"):
        n = int(path.name.removeprefix("replay_buffer_").removesuffix("_steps.pkl"))
        if _checkpoint_path(work, n).exists():
            steps.append(n)
    return max(steps) if steps else None


def evaluate_goal_policy(
    act: Callable[[np.ndarray], np.ndarray], env: AntGoalEnv, n_episodes: int, seed: int
) -> dict[str, float | None]:
    """
    Success at reaching targets: episodes of a policy on the seeded targets ``seed + i``.

    :param act: maps the skill observation to an action
    :param env: the skill env
    :param n_episodes: episodes
    :param seed: the first episode's reset seed
    :return: ``success_rate``, ``flip_rate`` and ``mean_steps_to_reach`` (None when none reached)
    """
    episodes = collect_episodes(env, act, n_episodes=n_episodes, seed=seed, record_infos=True)
    success = [bool(episode["infos"]["success"][-1]) for episode in episodes]
    flipped = [bool(episode["infos"]["flipped"][-1]) for episode in episodes]
    lengths = [len(episode["rewards"]) for episode, ok in zip(episodes, success, strict=True) if ok]
    return {
        "success_rate": float(np.mean(success)),
        "flip_rate": float(np.mean(flipped)),
        "mean_steps_to_reach": float(np.mean(lengths)) if lengths else None,
    }


class GoalProgressCallback(BaseCallback):
    """
    Count the training episodes' outcomes, and every ``checkpoint_freq`` steps save a checkpoint (model, replay
    buffer), evaluate it and append a progress row.

    The checkpoint is taken at the end of the step's rollout (SB3's ``on_rollout_end``), once the step's transition
    is in the replay buffer and before the step's gradient update: a resumed run has every transition, and misses
    that one update.

    :param work: the work directory
    :param config: the run's settings
    :param eval_env: the evaluation env
    :param rows: the rows so far (a resumed run's), appended to
    :param seconds: training wall time of the previous sessions
    :param verbose: 1 prints each row
    """

    model: SAC  # BaseCallback types it as any algorithm; this one checkpoints a SAC run's replay buffer

    def __init__(
        self,
        work: Path,
        config: GoalRunConfig,
        eval_env: AntGoalEnv,
        rows: list[dict[str, Any]],
        seconds: float = 0.0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.work = work
        self.config = config
        self.eval_env = eval_env
        self.rows = rows
        self.previous_seconds = seconds
        self.episodes = int(rows[-1]["episodes"]) if rows else 0
        self._window: list[tuple[bool, bool]] = []

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._last_time, self._last_steps = self._start, int(self.num_timesteps)

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self._window.append((bool(info.get("success", False)), bool(info.get("flipped", False))))
        return True

    def _on_rollout_end(self) -> None:
        if self.num_timesteps % self.config.checkpoint_freq == 0:
            self.checkpoint()

    def save_model(self) -> None:
        """Write the model of the current step (replacing one of the same step)."""
        path = _checkpoint_path(self.work, int(self.num_timesteps))
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomically(path, self.model.save)

    def checkpoint(self) -> None:
        """Save the model and the replay buffer (the previous buffer is then removed), evaluate, write the row; nothing
        when this step has its row already."""
        steps = int(self.num_timesteps)
        if self.rows and self.rows[-1]["steps"] == steps:
            return
        self.save_model()
        buffer = _buffer_path(self.work, steps)
        _write_atomically(buffer, self.model.save_replay_buffer)
        for old in self.work.glob("replay_buffer_*_steps.pkl"):
            if old != buffer:
                old.unlink()
        now = time.perf_counter()
        steps_per_second = (steps - self._last_steps) / max(now - self._last_time, 1e-9)
        model = self.model

        def act(obs: np.ndarray) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

        evaluation = evaluate_goal_policy(act, self.eval_env, self.config.eval_episodes, self.config.seed + EVAL_SEED_OFFSET)
        self.episodes += len(self._window)
        window = np.array(self._window, dtype=bool).reshape(-1, 2)
        row = {
            "steps": steps,
            "episodes": self.episodes,
            "train_episodes": len(window),
            "train_success_rate": float(window[:, 0].mean()) if len(window) else None,
            "train_flip_rate": float(window[:, 1].mean()) if len(window) else None,
            "eval_success_rate": evaluation["success_rate"],
            "eval_flip_rate": evaluation["flip_rate"],
            "eval_mean_steps_to_reach": evaluation["mean_steps_to_reach"],
            "seconds": self.previous_seconds + (time.perf_counter() - self._start),
            "steps_per_second": steps_per_second,
        }
        self._window = []
        self.rows.append(row)
        _write_progress(self.work, self.config, self.rows)
        self._last_time, self._last_steps = time.perf_counter(), steps
        if self.verbose:
            print(
                f"step {steps}: eval success {row['eval_success_rate']:.2f} (flips {row['eval_flip_rate']:.2f}), "
                f"training episodes {row['train_episodes']}, {steps_per_second:.1f} steps/s (evaluations included)"
            )


PROGRESS_COLUMNS = (
    "steps",
    "episodes",
    "train_episodes",
    "train_success_rate",
    "train_flip_rate",
    "eval_success_rate",
    "eval_flip_rate",
    "eval_mean_steps_to_reach",
    "seconds",
    "steps_per_second",
)


def _write_progress(work: Path, config: GoalRunConfig, rows: Sequence[Mapping[str, Any]]) -> None:
    """``progress.json`` (the settings and the rows) and ``progress.csv`` (the rows), each written atomically."""
    payload = {"config": config.as_dict(), "rows": list(rows)}
    _write_atomically(work / "progress.json", lambda tmp: tmp.write_text(json.dumps(payload, indent=1)))

    def write_csv(tmp: Path) -> None:
        with tmp.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=PROGRESS_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)

    _write_atomically(work / "progress.csv", write_csv)


def read_progress(work_dir: str | Path) -> list[dict[str, Any]]:
    """
    The progress rows of a run (``progress.json``), one per checkpoint.

    :param work_dir: the run's work directory
    :return: the rows (empty for a run without any)
    """
    path = Path(work_dir) / "progress.json"
    return list(json.loads(path.read_text())["rows"]) if path.exists() else []


def _check_config(work: Path, config: GoalRunConfig) -> None:
    """Write ``config.json`` for a new run; for an existing one, raise ``ValueError`` naming each setting that differs."""
    path = work / "config.json"
    new = config.as_dict()
    if not path.exists():
        _write_atomically(path, lambda tmp: tmp.write_text(json.dumps(new, indent=1)))
        return
    old = json.loads(path.read_text())
    changed = {key: (old.get(key), value) for key, value in new.items() if old.get(key) != value}
    if changed:
        details = "; ".join(f"{key}: the run has {was!r}, given {now!r}" for key, (was, now) in changed.items())
        raise ValueError(
            f"{work} holds a run with other settings ({details}): resume it with the same settings, or use another --work-dir"
        )


def _sac_settings(sac_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    settings = {**SAC_DEFAULTS, **(sac_kwargs or {})}
    unknown = set(settings) - set(SAC_DEFAULTS)
    if unknown:
        raise ValueError(f"Unknown SAC settings {sorted(unknown)}: expected some of {sorted(SAC_DEFAULTS)}")
    settings["net_arch"] = [int(width) for width in settings["net_arch"]]
    return settings


def _new_model(env: AntGoalEnv, settings: Mapping[str, Any], seed: int, device: str) -> SAC:
    kwargs = {key: value for key, value in settings.items() if key != "net_arch"}
    return SAC(
        "MlpPolicy", env, seed=seed, device=device, verbose=0, policy_kwargs={"net_arch": list(settings["net_arch"])}, **kwargs
    )


def train_goal_policy(
    work_dir: str | Path,
    steps: int = DEFAULT_STEPS,
    *,
    seed: int = 0,
    checkpoint_freq: int = DEFAULT_CHECKPOINT_FREQ,
    eval_episodes: int = DEFAULT_EVAL_EPISODES,
    sac_kwargs: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    device: str = "auto",
    progress_bar: bool = False,
    verbose: int = 0,
    callback: BaseCallback | None = None,
) -> GoalTraining:
    """
    Train (or resume) SAC on :class:`AntGoalEnv` up to ``steps`` environment steps.

    A work directory with a checkpoint is resumed from its newest one (:func:`latest_checkpoint`): the model, its
    optimisers and entropy coefficient, its step count and its replay buffer; progress rows after that checkpoint
    (written by a session interrupted later) are dropped. A run that has ``steps`` already only writes its final
    policy again. Every ``checkpoint_freq`` steps, and at the end, a checkpoint is written and evaluated
    (:class:`GoalProgressCallback`).

    :param work_dir: the run's folder (the module docstring lists what it holds)
    :param steps: the total environment steps of the run (not of this session)
    :param seed: seed of SAC and the training env; the evaluation targets use ``seed + 10_000 + i``
    :param checkpoint_freq: steps between checkpoints
    :param eval_episodes: deterministic evaluation episodes per checkpoint
    :param sac_kwargs: overrides of :data:`SAC_DEFAULTS` (e.g. ``net_arch``, ``learning_starts``, ``batch_size``)
    :param env_kwargs: :class:`AntGoalEnv`'s keyword arguments (``reach_radius``, ``max_episode_steps``, ...)
    :param device: torch device of SAC
    :param progress_bar: SB3's progress bar
    :param verbose: 1 prints each checkpoint's row
    :param callback: another SB3 callback run during training (e.g. one that stops it)
    :return: the model, the progress rows, where this session started, the final policy's path
    :raises ValueError: for settings out of range, or other settings than those of the run in ``work_dir``
    """
    for name, value in (("steps", steps), ("checkpoint_freq", checkpoint_freq), ("eval_episodes", eval_episodes)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"Expected a positive integer for {name}, got {value!r}")
    settings = _sac_settings(sac_kwargs)
    env_settings = dict(env_kwargs or {})
    env, eval_env = AntGoalEnv(**env_settings), AntGoalEnv(**env_settings)
    config = GoalRunConfig(int(seed), int(checkpoint_freq), int(eval_episodes), settings, env_settings)
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    _check_config(work, config)
    resumed_from = latest_checkpoint(work) or 0
    rows = [row for row in read_progress(work) if row["steps"] <= resumed_from]
    if resumed_from:
        model = SAC.load(_checkpoint_path(work, resumed_from), env=env, device=device)
        model.load_replay_buffer(_buffer_path(work, resumed_from))
        model.set_random_seed(int(seed) + resumed_from)
        if verbose:
            buffer = cast(ReplayBuffer, model.replay_buffer)  # load_replay_buffer has just set it
            print(f"Resuming {work} from step {resumed_from} ({buffer.size()} transitions in the buffer)")
    else:
        model = _new_model(env, settings, int(seed), device)
    progress = GoalProgressCallback(work, config, eval_env, rows, rows[-1]["seconds"] if rows else 0.0, verbose)
    remaining = int(steps) - int(model.num_timesteps)
    try:
        if remaining > 0:
            callbacks = CallbackList([progress, callback]) if callback is not None else progress
            model.learn(remaining, callback=callbacks, reset_num_timesteps=False, progress_bar=progress_bar)
            if progress.rows and progress.rows[-1]["steps"] == model.num_timesteps:
                progress.save_model()  # its checkpoint was taken before the last gradient update
            else:
                progress.checkpoint()
        policy_path = work / POLICY_FILE
        _write_atomically(policy_path, model.save)
    finally:
        env.close()
        eval_env.close()
    return GoalTraining(model, progress.rows, resumed_from, policy_path)


def load_goal_policy(path: str | Path, device: str = "cpu") -> SAC:
    """
    A trained goal-reaching policy (:func:`train_goal_policy`'s ``goal_policy.zip``, or any of its checkpoints).

    :param path: the SAC zip file
    :param device: torch device
    :raises FileNotFoundError: for a missing file
    :raises ValueError: for a model whose observation or action space is not the skill's
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"No goal-reaching policy at {str(path)!r} (train one with sb3-tap collect antmaze-policy)")
    model = SAC.load(path, device=device)
    obs_shape, action_shape = model.observation_space.shape, model.action_space.shape
    if obs_shape != (GOAL_OBS_DIM,) or action_shape != (8,):
        raise ValueError(
            f"Expected a goal-reaching ant policy (observation ({GOAL_OBS_DIM},), action (8,)), got observation "
            f"{obs_shape} and action {action_shape} in {path}"
        )
    return model
