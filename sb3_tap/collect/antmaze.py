"""AntMaze datasets of a goal-reaching ant steered by waypoints, in the manner of Minari's ``D4RL/antmaze/*``.

The low-level policy is trained once (:mod:`sb3_tap.collect.ant_goal`, hours: the command is there); with it the
datasets regenerate in minutes (seeded: the same command and policy file write the same arrays)::

    export MINARI_DATASETS_PATH=$PWD/datasets
    POLICY=benchmarks/models/ant_goal_sac.zip    # sb3-tap collect antmaze-policy's goal_policy.zip
    sb3-tap collect maze --env AntMaze_UMaze-v5  --policy $POLICY --steps 100000 --seed 0   # sb3tap/antmaze/umaze-v0
    sb3-tap collect maze --env AntMaze_Medium-v5 --policy $POLICY --steps 100000 --seed 0   # sb3tap/antmaze/medium-v0
    sb3-tap collect maze --env AntMaze_Large-v5  --policy $POLICY --steps 100000 --seed 0   # sb3tap/antmaze/large-v0

What Minari does (``Farama-Foundation/minari-dataset-generation-scripts``: ``scripts/antmaze/
create_antmaze_dataset.py`` and ``scripts/antmaze/controller.py``), and what this module keeps:

- **planner and waypoints**: PointMaze's (Q-iteration over the maze cells; waypoints the cell centres of the path,
  those past the first moved by ``-U[0, 0.2)`` per axis, the goal itself last), the next waypoint taken within
  **0.45** of the current one. Kept: :class:`AntWaypointController` is :class:`~sb3_tap.collect.maze.WaypointRoute`
  (shared with PointMaze's controller, which also re-plans when pushed off its path) with that threshold.
- **low-level policy**: a SAC goal-reaching ant given the ant's observation and the waypoint's offset, Minari's in
  the world frame; here :func:`~sb3_tap.collect.ant_goal.goal_observation`, the offset in the ant's heading frame,
  with :mod:`~sb3_tap.collect.ant_goal`'s policy (its training differs from Minari's: see there).
- **noise**: ``N(0, 0.2)`` added to each action, clipped to [-1, 1]. Kept. Minari's SAC actions are sampled
  (``model.predict`` is stochastic by default); here they are the policy's deterministic ones (so that the noise,
  from one seeded generator, is all the randomness, and a seed gives the same arrays).
- **env and episodes**: Minari's ``D4RL/antmaze/umaze-v1`` runs the fixed-goal map (goal (1, 1), start (3, 1)),
  ``continuing_task=True, reset_target=False``, and a 1M-step stream reset only at its 200k-step checkpoints (its
  ``-diverse`` ids draw goals and starts among all cells). **Here** as the PointMaze collector: the registered map
  (goal and start drawn among all free cells, with AntMaze's position noise), ``continuing_task=True,
  reset_target=True`` (reaching a goal, within 0.45, draws a new one at once), episodes cut at the env's time limit
  (UMaze 700, Medium and Large 1000 steps), each from a fresh seeded reset; the step infos keep ``success``.
- **reference scores**: Minari's ``create_dataset(eval_env=..., expert_policy=controller)``: 100 episodes of a
  uniform random policy and of the controller (noiseless) in the evaluation env, the same id with Minari's
  evaluation map (D4RL's ``*_EVAL`` maps: UMaze start (1, 3), goal (3, 3), on the U *mirrored* left to right, so the
  evaluation layout is not the data's; Medium start (1, 1), goal (6, 6), and Large (1, 1), (7, 9), on the registered
  layouts), ``continuing_task=True, reset_target=False``. Kept (:func:`~sb3_tap.collect.maze.evaluation_env_spec`),
  stored as the dataset's ``eval_env``.

Observations are AntMaze's dict (``observation``: the ant's 105 values, ``achieved_goal``, ``desired_goal``), as
float32; :func:`sb3_tap.data.load_episodes` flattens them to 107. Minari's infos ``qpos``, ``qvel`` and ``goal`` are
not stored (they are in the observation). Total steps: Minari writes 1M per maze; ``--steps`` defaults to 100k here.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import SAC

from sb3_tap.collect.ant_goal import REACH_RADIUS, goal_observation, load_goal_policy
from sb3_tap.collect.maze import (
    ANT_MAZES,
    DEFAULT_STEPS,
    WAYPOINT_JITTER,
    DataPolicy,
    MazeCollection,
    MazeOptions,
    Unpack,
    WaypointRoute,
    generate_maze_dataset,
    maze_spec,
)

#: Minari's AntMaze controller: the next waypoint within 0.45 (AntMaze's goal radius, the skill's reach radius)
ANT_WAYPOINT_THRESHOLD = REACH_RADIUS
#: Minari's action noise on AntMaze
ANT_NOISE_STD = 0.2

#: maps the skill observation (:func:`~sb3_tap.collect.ant_goal.goal_observation`) to the ant's action
Skill = Callable[[np.ndarray], np.ndarray]


class AntWaypointController(WaypointRoute):
    """
    The AntMaze data policy without its noise: a goal-reaching ant policy whose target is the current waypoint of a
    :class:`~sb3_tap.collect.maze.WaypointRoute`. Call :meth:`reset` at each new episode.

    :param maze: the env's ``Maze`` (``env.unwrapped.maze``)
    :param skill: the goal-reaching policy (skill observation -> action)
    :param waypoint_threshold: distance at which a waypoint counts as reached (Minari: 0.45)
    :param waypoint_jitter: waypoints past the first are cell centres minus ``U[0, jitter)`` per axis (Minari: 0.2)
    :param rng: the generator of the jitter
    """

    def __init__(
        self,
        maze: Any,
        skill: Skill,
        waypoint_threshold: float = ANT_WAYPOINT_THRESHOLD,
        waypoint_jitter: float = WAYPOINT_JITTER,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.skill = skill
        super().__init__(maze, waypoint_threshold, waypoint_jitter, rng)

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """
        The action for one observation of the AntMaze env.

        :param obs: the env's dict observation
        :return: float32 action in [-1, 1]
        """
        target = self.target(obs)
        action = self.skill(goal_observation(obs["observation"], obs["achieved_goal"], target))
        return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0).astype(np.float32)


def sac_skill(model: SAC) -> Skill:
    """The deterministic actions of a SAC goal-reaching policy.

    :param model: the policy (:func:`~sb3_tap.collect.ant_goal.load_goal_policy`)
    """

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    return act


def ant_data_policy(skill: Skill, name: str = "a goal-reaching ant policy") -> DataPolicy:
    """
    The AntMaze data policy of a skill, for :func:`~sb3_tap.collect.maze.generate_maze_dataset`.

    :param skill: the goal-reaching policy
    :param name: what the datasets' description calls it (e.g. the policy file and its hash)
    """

    def make_controller(maze: Any, rng: np.random.Generator) -> AntWaypointController:
        return AntWaypointController(maze, skill, rng=rng)

    return DataPolicy(
        make_controller,
        "QIteration+SAC goal-reaching ant (sb3_tap.collect.antmaze)",
        f"{name} (SAC, trained by sb3-tap collect antmaze-policy; deterministic actions) toward the waypoints of a "
        f"Q-iteration planner on the maze grid (the next one within {ANT_WAYPOINT_THRESHOLD})",
        "sb3_tap.collect.antmaze",
    )


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file, in hex.

    :param path: the file
    """
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def generate_antmaze_dataset(
    env_id: str,
    policy: str | Path,
    dataset_id: str | None = None,
    steps: int = DEFAULT_STEPS,
    seed: int = 0,
    dense: bool = False,
    *,
    device: str = "cpu",
    **options: Unpack[MazeOptions],
) -> MazeCollection:
    """
    Write an AntMaze dataset of the goal-reaching ant steered by waypoints (the protocol is in the module docstring):
    :func:`~sb3_tap.collect.maze.generate_maze_dataset` with the ant's data policy.

    :param env_id: ``AntMaze_UMaze-v5``, ``AntMaze_Medium-v5`` or ``AntMaze_Large-v5`` (a ``*Dense-v5`` id implies
        ``dense``)
    :param policy: the goal-reaching policy's file (``sb3-tap collect antmaze-policy``'s ``goal_policy.zip``)
    :param dataset_id: the Minari id (default :func:`~sb3_tap.collect.maze.maze_dataset_id`:
        ``NAMESPACE/antmaze/umaze[-dense]-v0``)
    :param steps: steps to collect (the last episode completed)
    :param seed: the seed of everything (how: :func:`~sb3_tap.collect.maze.generate_maze_dataset`)
    :param dense: the dense reward variant (``exp(-distance)``; the ``*Dense-v5`` env)
    :param device: torch device of the policy
    :param options: keyword only, :func:`~sb3_tap.collect.maze.generate_maze_dataset`'s
        (:class:`~sb3_tap.collect.maze.MazeOptions`): ``namespace``, ``noise_std`` (default :data:`ANT_NOISE_STD`, 0.2,
        Minari's), ``ref_episodes``, ``max_episode_steps`` (default the env's time limit, UMaze 700, Medium and Large
        1000), ``overwrite``, ``progress_bar``, ``verbose``
    :return: the dataset and the figures measured
    :raises ValueError: for a maze that is not an AntMaze one, or a policy that is not a goal-reaching ant's
    :raises FileNotFoundError: for a missing policy file
    """
    if maze_spec(env_id).agent != "antmaze":
        raise ValueError(
            f"Expected an AntMaze env, one of {list(ANT_MAZES)}, got {env_id!r} (PointMaze needs no policy: "
            "sb3_tap.collect.maze.generate_pointmaze_dataset)"
        )
    model = load_goal_policy(policy, device)
    name = f"the goal-reaching ant policy {Path(policy).name} (sha256 {file_sha256(policy)[:16]})"
    options.setdefault("noise_std", ANT_NOISE_STD)
    return generate_maze_dataset(env_id, ant_data_policy(sac_skill(model), name), dataset_id, steps, seed, dense, **options)
