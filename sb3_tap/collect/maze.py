"""PointMaze datasets of a waypoint controller, in the manner of Minari's ``D4RL/pointmaze/*``; the planner, the
waypoints (:class:`WaypointRoute`) and the generation (:func:`generate_maze_dataset`) are shared with the AntMaze
datasets of :mod:`sb3_tap.collect.antmaze`, whose ant follows the same waypoints.

Regeneration (seeded: the same command writes the same arrays; no learning: 34 s for the 100k steps of UMaze,
reference scores included, on one core of a busy 2-core machine; Medium and Large have longer reference episodes)::

    export MINARI_DATASETS_PATH=$PWD/datasets
    sb3-tap collect maze --env PointMaze_UMaze-v3  --steps 100000 --seed 0           # sb3tap/pointmaze/umaze-v0
    sb3-tap collect maze --env PointMaze_UMaze-v3  --steps 100000 --seed 0 --dense   # sb3tap/pointmaze/umaze-dense-v0
    sb3-tap collect maze --env PointMaze_Medium-v3 --steps 100000 --seed 0           # sb3tap/pointmaze/medium-v0
    sb3-tap collect maze --env PointMaze_Medium-v3 --steps 100000 --seed 0 --dense   # sb3tap/pointmaze/medium-dense-v0
    sb3-tap collect maze --env PointMaze_Large-v3  --steps 100000 --seed 0           # sb3tap/pointmaze/large-v0
    sb3-tap collect maze --env PointMaze_Large-v3  --steps 100000 --seed 0 --dense   # sb3tap/pointmaze/large-dense-v0

What Minari does (``Farama-Foundation/minari-dataset-generation-scripts``: ``scripts/pointmaze/
create_pointmaze_dataset.py`` and ``scripts/pointmaze/controller.py``; the QIteration planner as in Minari's tutorial
``docs/tutorials/dataset_creation/point_maze_dataset.py``), and what this module keeps:

- **planner**: Q-value iteration over the cells of the maze map (4 moves, reward 1 for stepping into the goal cell,
  discount 0.99); the greedy path from the ball's cell to the goal's cell gives the waypoints (cell centres). Kept
  (:class:`QIterationPlanner`); here a move into a wall stays put and the goal is absorbing, which gives the same
  shortest paths.
- **controller**: PD on the ball's position toward the current waypoint, ``action = 10 (waypoint - xy) - 1 velocity``,
  clipped to [-1, 1]; the next waypoint is taken within 0.1 of the current one; waypoints past the first are cell
  centres moved by ``-U[0, 0.2)`` per axis (a little spread of the paths); the last waypoint is the goal itself.
  Kept (:class:`WaypointController`); here the path is also re-planned when the noise pushes the ball off it.
- **noise**: ``N(0, 0.5)`` added to each action, then clipped to [-1, 1]. Kept (``noise_std``).
- **env**: ``continuing_task=True, reset_target=True``: reaching the goal (within 0.45) draws a new goal at once, the
  ball stays where it is. Kept. The dense variants are the ``*Dense-v3`` ids (reward ``exp(-distance)``; sparse:
  ``1`` within 0.45 of the goal, else ``0``).
- **episodes**: Minari runs one stream of 1M steps (``max_episode_steps=1e6``, recorded in the dataset's env spec) and
  cuts it into an episode at every reached goal (``truncations`` set on the ``success`` step). **Here episodes end at
  the env's own time limit** (UMaze 300, Medium 600, Large 800 steps, gymnasium-robotics' registration), each from a
  fresh seeded reset, so one episode holds several goals (issue 33); ``success`` (a goal reached at that step) is kept
  in the step infos, which is where Minari's episode cuts are.
- **reference scores**: Minari's ``create_dataset(eval_env=..., expert_policy=controller)`` runs 100 episodes of a
  uniform random policy (``ref_min_score``) and of the noiseless controller (``ref_max_score``) in the *evaluation*
  env: the same id with a maze map whose only goal cell is fixed (UMaze (1, 1), Medium (6, 6), Large (7, 9); the ball
  starts in any other free cell), ``continuing_task=True, reset_target=False`` (the goal stays: an episode scores the
  steps spent on it), at the registered time limit. Kept (:func:`evaluation_env_spec`, ``ref_episodes``; here every
  reference episode has its own reset seed, where Minari seeds the first reset only), and that evaluation env is
  stored with the dataset, so ``make_eval_env()`` rebuilds it.

Observations are the env's dict (``observation`` = position and velocity, ``achieved_goal``, ``desired_goal``), stored
as float32 (the other collected datasets' dtype); :func:`sb3_tap.data.load_episodes` flattens them to observation +
desired goal. Minari's arrays ``qpos``, ``qvel`` and ``goal`` in the infos are not stored (they are in the observation).
Total steps: Minari writes 1M per maze; ``--steps`` defaults to 100k here (the last episode is completed).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypedDict

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari import MinariDataset

from sb3_tap.collect.envs import env_spec_of
from sb3_tap.collect.rollouts import collect_episodes, mean_return, random_policy_score
from sb3_tap.collect.writer import write_dataset

if sys.version_info >= (3, 11):
    from typing import Unpack
else:  # typing_extensions comes with gymnasium and torch
    from typing_extensions import Unpack

#: a maze cell as ``(row, column)`` of the maze map
Cell = tuple[int, int]

#: the four moves of the planner, ``(d_row, d_column)``
MOVES: tuple[Cell, ...] = ((-1, 0), (1, 0), (0, -1), (0, 1))

# Minari's controller (scripts/pointmaze/controller.py) and script (create_pointmaze_dataset.py).
P_GAIN = 10.0
D_GAIN = -1.0
WAYPOINT_THRESHOLD = 0.1
WAYPOINT_JITTER = 0.2
NOISE_STD = 0.5
#: gymnasium-robotics' goal radius (success, sparse reward, termination of the episodic task)
GOAL_RADIUS = 0.45

#: episodes of each reference policy (Minari's ``num_episodes_average_score`` default)
REF_EPISODES = 100
# Seed offsets of the reference and success evaluations, so that no stream repeats the data's resets.
REF_SEED_OFFSET = 1_000_000
SUCCESS_SEED_OFFSET = 2_000_000

DEFAULT_NAMESPACE = "sb3tap"
DEFAULT_STEPS = 100_000


@dataclass(frozen=True)
class MazeSpec:
    """One maze layout of one agent (the PointMaze ball or the AntMaze ant).

    :param env_id: the sparse-reward env id, e.g. ``PointMaze_UMaze-v3``
    :param dense_env_id: the dense-reward env id, e.g. ``PointMaze_UMazeDense-v3``
    :param name: the layout name of the dataset ids (``umaze``, as Minari's ``D4RL/pointmaze/umaze-v2``)
    :param eval_goal_cell: the fixed goal cell of Minari's evaluation map
    :param agent: the agent part of the dataset ids: ``pointmaze`` or ``antmaze`` (as Minari's ``D4RL/antmaze/*``)
    :param eval_reset_cell: the fixed start cell of Minari's evaluation map (its AntMaze maps have one); None: the
        agent starts in any free cell but the goal's (its PointMaze maps)
    :param eval_layout: the walls (``1``) and free cells (``0``) of Minari's evaluation map when they are not the
        registered map's (AntMaze UMaze: D4RL's ``U_MAZE_EVAL``, the U mirrored); None: the registered map's
    """

    env_id: str
    dense_env_id: str
    name: str
    eval_goal_cell: Cell
    agent: str = "pointmaze"
    eval_reset_cell: Cell | None = None
    eval_layout: tuple[tuple[int, ...], ...] | None = None


#: the mazes of Minari's D4RL/pointmaze datasets that this collector makes, by sparse env id
MAZES: dict[str, MazeSpec] = {
    spec.env_id: spec
    for spec in (
        MazeSpec("PointMaze_UMaze-v3", "PointMaze_UMazeDense-v3", "umaze", (1, 1)),
        MazeSpec("PointMaze_Medium-v3", "PointMaze_MediumDense-v3", "medium", (6, 6)),
        MazeSpec("PointMaze_Large-v3", "PointMaze_LargeDense-v3", "large", (7, 9)),
    )
}

#: D4RL's ``U_MAZE_EVAL`` without its marks: the registered U mirrored left to right (the opening of its middle wall on
#: the left), the layout of Minari's AntMaze UMaze evaluation env
ANT_UMAZE_EVAL_LAYOUT = ((1, 1, 1, 1, 1), (1, 0, 0, 0, 1), (1, 0, 1, 1, 1), (1, 0, 0, 0, 1), (1, 1, 1, 1, 1))

#: the mazes of Minari's D4RL/antmaze datasets, by sparse env id (gymnasium-robotics' v5 ant: its observation holds
#: the contact forces); the evaluation maps are Minari's ``EVAL_ENV_MAPS`` (``scripts/antmaze/
#: create_antmaze_dataset.py``, D4RL's ``*_EVAL`` maps): UMaze's is the U mirrored (its opening on the other side),
#: Medium's and Large's the registered layouts. Their data policy is :mod:`sb3_tap.collect.antmaze`'s.
ANT_MAZES: dict[str, MazeSpec] = {
    spec.env_id: spec
    for spec in (
        MazeSpec("AntMaze_UMaze-v5", "AntMaze_UMazeDense-v5", "umaze", (3, 3), "antmaze", (1, 3), ANT_UMAZE_EVAL_LAYOUT),
        MazeSpec("AntMaze_Medium-v5", "AntMaze_MediumDense-v5", "medium", (6, 6), "antmaze", (1, 1)),
        MazeSpec("AntMaze_Large-v5", "AntMaze_LargeDense-v5", "large", (7, 9), "antmaze", (1, 1)),
    )
}

#: every maze a collector of this package makes data in, PointMaze first
ALL_MAZES: dict[str, MazeSpec] = {**MAZES, **ANT_MAZES}


def maze_spec(env_id: str) -> MazeSpec:
    """
    The :class:`MazeSpec` of a PointMaze or AntMaze id (sparse or dense).

    :param env_id: e.g. ``PointMaze_UMaze-v3``, ``PointMaze_UMazeDense-v3`` or ``AntMaze_UMaze-v5``
    :raises ValueError: for any other id, naming the ids expected
    """
    for spec in ALL_MAZES.values():
        if env_id in (spec.env_id, spec.dense_env_id):
            return spec
    raise ValueError(
        f"Unknown maze env {env_id!r}: expected one of {list(ALL_MAZES)} (pass --dense, or dense=True, for the dense "
        "reward variant)"
    )


def maze_dataset_id(env_id: str, dense: bool = False, namespace: str = DEFAULT_NAMESPACE, version: int = 0) -> str:
    """
    The dataset id of a maze's waypoint data: ``NAMESPACE/AGENT/MAZE[-dense]-vN`` (AGENT ``pointmaze`` or
    ``antmaze``), as Minari's ``D4RL/pointmaze/umaze-dense-v2``.

    :param env_id: a PointMaze or AntMaze id (sparse or dense; a dense id implies ``dense``)
    :param dense: the dense reward variant
    :param namespace: Minari namespace
    :param version: dataset version
    """
    spec = maze_spec(env_id)
    dense = dense or env_id == spec.dense_env_id
    return f"{namespace}/{spec.agent}/{spec.name}{'-dense' if dense else ''}-v{version}"


def _env_id(env_id: str, dense: bool) -> str:
    spec = maze_spec(env_id)
    return spec.dense_env_id if dense or env_id == spec.dense_env_id else spec.env_id


def collection_env_spec(env_id: str, dense: bool = False, max_episode_steps: int | None = None) -> EnvSpec:
    """
    The spec of the env the data is collected in: a new goal at each reached one (``continuing_task=True,
    reset_target=True``), episodes cut at the registered time limit (or ``max_episode_steps``).

    :param env_id: a PointMaze or AntMaze id
    :param dense: the dense reward variant
    :param max_episode_steps: another time limit (None: the registered one: PointMaze UMaze 300, Medium 600, Large
        800; AntMaze UMaze 700, Medium and Large 1000)
    """
    base = env_spec_of(_env_id(env_id, dense))
    kwargs = {**base.kwargs, "continuing_task": True, "reset_target": True}
    limit = base.max_episode_steps if max_episode_steps is None else int(max_episode_steps)
    return dataclasses.replace(base, kwargs=kwargs, max_episode_steps=limit)


def evaluation_maze_map(env_id: str) -> list[list[int | str]]:
    """Minari's evaluation map of a maze: the registered map (AntMaze UMaze: the mirrored U of
    :attr:`MazeSpec.eval_layout`) with its one goal cell marked ``"g"`` and, for AntMaze, its one start cell marked
    ``"r"`` (PointMaze's ball starts in any other free cell).

    :param env_id: a PointMaze or AntMaze id
    """
    spec = maze_spec(env_id)
    layout = spec.eval_layout if spec.eval_layout is not None else env_spec_of(spec.env_id).kwargs["maze_map"]
    maze_map: list[list[int | str]] = [list(row) for row in layout]
    row, column = spec.eval_goal_cell
    maze_map[row][column] = "g"
    if spec.eval_reset_cell is not None:
        row, column = spec.eval_reset_cell
        maze_map[row][column] = "r"
    return maze_map


def evaluation_env_spec(env_id: str, dense: bool = False) -> EnvSpec:
    """
    The evaluation env of Minari's PointMaze datasets (the reference scores are measured in it, and it is stored as
    the dataset's ``eval_env``): a fixed goal cell (:func:`evaluation_maze_map`), ``continuing_task=True,
    reset_target=False`` (the goal stays when reached: an episode scores the steps spent on it), the registered time
    limit. The same for AntMaze (Minari's ``D4RL/antmaze/*-v1``).

    :param env_id: a PointMaze or AntMaze id
    :param dense: the dense reward variant
    """
    base = env_spec_of(_env_id(env_id, dense))
    kwargs = {**base.kwargs, "maze_map": evaluation_maze_map(env_id), "continuing_task": True, "reset_target": False}
    return dataclasses.replace(base, kwargs=kwargs)


class QIterationPlanner:
    """
    Shortest paths between the cells of a maze map by Q-value iteration, as Minari's (and D4RL's) waypoint planner.

    States are the free cells, actions the four moves (:data:`MOVES`); a move into a wall or off the map stays put,
    stepping into the goal cell earns 1 and ends the episode. With discount ``gamma < 1`` the greedy actions of the
    converged Q-values follow a shortest path. Q-values are cached per goal cell (a maze has few cells, and goals
    recur).

    :param maze_map: the maze as rows of cells: ``1`` a wall, anything else free (``0``, ``"g"``, ``"r"``, ``"c"``)
    :param gamma: the discount
    """

    def __init__(self, maze_map: Sequence[Sequence[int | str]], gamma: float = 0.99) -> None:
        rows = {len(row) for row in maze_map}
        if not maze_map or len(rows) != 1 or 0 in rows:
            raise ValueError(f"Expected a maze map of equal, non-empty rows, got rows of lengths {sorted(rows)}")
        if not 0.0 < gamma < 1.0:
            raise ValueError(f"Expected a discount in (0, 1), got {gamma}")
        # `cell == 1` and not `cell in (1, "1")`: gymnasium-robotics marks walls with the integer 1 only.
        self.free = np.array([[cell != 1 for cell in row] for row in maze_map], dtype=bool)
        self.gamma = gamma
        n_rows, n_columns = self.free.shape
        r, c = np.meshgrid(np.arange(n_rows), np.arange(n_columns), indexing="ij")
        # next_cells[row, col, move] = the cell a move leads to (the same cell when blocked)
        self.next_rows = np.empty((n_rows, n_columns, len(MOVES)), dtype=np.int64)
        self.next_columns = np.empty_like(self.next_rows)
        for move, (d_row, d_column) in enumerate(MOVES):
            nr, nc = r + d_row, c + d_column
            inside = (nr >= 0) & (nr < n_rows) & (nc >= 0) & (nc < n_columns)
            nr, nc = np.where(inside, nr, r), np.where(inside, nc, c)
            blocked = ~self.free[nr, nc]
            self.next_rows[..., move] = np.where(blocked, r, nr)
            self.next_columns[..., move] = np.where(blocked, c, nc)
        self._q_cache: dict[Cell, np.ndarray] = {}

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, columns)`` of the map."""
        return self.free.shape  # type: ignore[return-value]

    def _check_cell(self, cell: Cell, what: str) -> Cell:
        row, column = int(cell[0]), int(cell[1])
        n_rows, n_columns = self.shape
        if not (0 <= row < n_rows and 0 <= column < n_columns):
            raise ValueError(f"The {what} cell {cell} is off the {n_rows}x{n_columns} map")
        if not self.free[row, column]:
            raise ValueError(f"The {what} cell {cell} is a wall")
        return row, column

    def q_values(self, goal: Cell) -> np.ndarray:
        """
        The converged Q-values toward a goal cell.

        :param goal: the goal cell ``(row, column)``
        :return: ``(rows, columns, 4)`` array; walls and unreachable cells are all zeros
        """
        goal = self._check_cell(goal, "goal")
        cached = self._q_cache.get(goal)
        if cached is not None:
            return cached
        into_goal = (self.next_rows == goal[0]) & (self.next_columns == goal[1])
        reward = into_goal.astype(np.float64)
        reward[goal] = 0.0  # the goal is absorbing: nothing more is earned there
        value = np.zeros(self.shape)
        q = reward
        # Values spread one cell per sweep, so as many sweeps as free cells always converge (exactly, in fact).
        for _ in range(int(self.free.sum()) + 1):
            next_value = np.where(into_goal, 0.0, value[self.next_rows, self.next_columns])
            q = reward + self.gamma * next_value
            q[~self.free] = 0.0
            q[goal] = 0.0
            new_value = q.max(axis=-1)
            if np.array_equal(new_value, value):
                break
            value = new_value
        self._q_cache[goal] = q
        return q

    def path(self, start: Cell, goal: Cell) -> list[Cell]:
        """
        The cells of a shortest path, greedy on the Q-values.

        :param start: the starting cell ``(row, column)``
        :param goal: the goal cell
        :return: the cells after ``start``, the last one ``goal``; empty when ``start`` is ``goal``
        :raises ValueError: for a cell off the map or in a wall, or a goal that cannot be reached from ``start``
        """
        start, goal = self._check_cell(start, "start"), self._check_cell(goal, "goal")
        q = self.q_values(goal)
        cells: list[Cell] = []
        cell = start
        while cell != goal:
            if q[cell].max() <= 0.0 or len(cells) > self.free.size:
                raise ValueError(f"The goal cell {goal} cannot be reached from {start} on this map")
            move = int(np.argmax(q[cell]))  # ties: the first of MOVES, as np.argmax (deterministic)
            cell = (int(self.next_rows[cell][move]), int(self.next_columns[cell][move]))
            cells.append(cell)
        return cells


class WaypointRoute:
    """
    The waypoints of a maze's data policies (Minari's ``WaypointController`` without its action): the cell centres
    of a :class:`QIterationPlanner` path from the agent's cell to the goal's, the goal itself last.

    :meth:`target` gives the waypoint to steer toward; the next one is taken once within ``waypoint_threshold`` of
    the current one. The path is planned anew when the goal moves (a new goal after a reached one) and when the agent
    leaves the cells of its current leg (pushed by the action noise), so it never steers toward a waypoint behind a
    wall. Call :meth:`reset` at each new episode. :class:`WaypointController` (PointMaze) steers a ball toward the
    target with a PD law, :class:`sb3_tap.collect.antmaze.AntWaypointController` an ant with a goal-reaching policy.

    :param maze: the env's ``Maze`` (``env.unwrapped.maze``: the map and the cell <-> position conversions)
    :param waypoint_threshold: distance at which a waypoint counts as reached (Minari: 0.1 for the ball, 0.45 for
        the ant)
    :param waypoint_jitter: waypoints past the first are cell centres minus ``U[0, jitter)`` per axis (Minari: 0.2),
        so that the paths spread a little; 0 for exact centres
    :param rng: the generator of the jitter (seeded by the caller, for reproducible data)
    """

    def __init__(
        self,
        maze: Any,
        waypoint_threshold: float = WAYPOINT_THRESHOLD,
        waypoint_jitter: float = WAYPOINT_JITTER,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.maze = maze
        self.planner = QIterationPlanner(maze.maze_map)
        self.waypoint_threshold = waypoint_threshold
        self.waypoint_jitter = waypoint_jitter
        self.rng = rng if rng is not None else np.random.default_rng()
        self.reset()

    def reset(self) -> None:
        """Forget the goal and the path (a new episode)."""
        self._goal: np.ndarray | None = None
        self._route: list[Cell] = []  # the path's cells from where it was planned; _route[_leg] is the current target
        self._targets: list[np.ndarray] = []
        self._leg = 0
        self.n_plans = 0

    def cell_of(self, xy: np.ndarray) -> Cell:
        """The free cell of a position (the nearest free cell when position noise puts it on a wall's border).

        :param xy: a position ``(x, y)``
        """
        row, column = (int(v) for v in self.maze.cell_xy_to_rowcol(np.asarray(xy, dtype=np.float64)))
        n_rows, n_columns = self.planner.shape
        if 0 <= row < n_rows and 0 <= column < n_columns and self.planner.free[row, column]:
            return row, column
        free = np.argwhere(self.planner.free)
        centres = np.array([self.maze.cell_rowcol_to_xy(cell) for cell in free])
        nearest = free[int(np.argmin(np.linalg.norm(centres - np.asarray(xy), axis=1)))]
        return int(nearest[0]), int(nearest[1])

    def _plan(self, position: np.ndarray, goal: np.ndarray) -> None:
        start = self.cell_of(position)
        cells = self.planner.path(start, self.cell_of(goal))
        self._route = [start, *cells]
        targets = []
        for index, cell in enumerate(cells[:-1]):
            centre = np.asarray(self.maze.cell_rowcol_to_xy(np.array(cell)), dtype=np.float64)
            if index > 0 and self.waypoint_jitter > 0:
                centre = centre - self.rng.uniform(size=2) * self.waypoint_jitter
            targets.append(centre)
        targets.append(np.array(goal, dtype=np.float64))  # the goal itself, not its cell's centre
        self._targets = targets
        self._leg = 0
        self._goal = np.array(goal, dtype=np.float64)
        self.n_plans += 1

    @property
    def waypoints(self) -> list[np.ndarray]:
        """The waypoints left, the current one first."""
        return self._targets[self._leg :]

    def target(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """
        The waypoint to steer toward from one observation of the maze env (planning anew and taking the next waypoint
        as needed).

        :param obs: the env's dict observation (``achieved_goal`` = the agent's position, ``desired_goal``)
        :return: the waypoint ``(x, y)``
        """
        position = np.asarray(obs["achieved_goal"], dtype=np.float64)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        if self._goal is None or np.linalg.norm(goal - self._goal) > 1e-3:
            self._plan(position, goal)
        elif self.cell_of(position) not in self._route[self._leg : self._leg + 2]:
            self._plan(position, goal)  # pushed off the leg being followed: its waypoint may be behind a wall
        if (
            self._leg < len(self._targets) - 1
            and np.linalg.norm(self._targets[self._leg] - position) <= self.waypoint_threshold
        ):
            self._leg += 1
        return self._targets[self._leg]


class WaypointController(WaypointRoute):
    """
    Minari's PointMaze data policy without its noise: a PD controller on the ball's position toward the waypoints of
    a :class:`WaypointRoute`.

    ``action = p_gain * (waypoint - position) + d_gain * velocity``, clipped to [-1, 1]. Call :meth:`reset` at each
    new episode.

    :param maze: the env's ``Maze`` (``env.unwrapped.maze``: the map and the cell <-> position conversions)
    :param p_gain: position gain (Minari: 10)
    :param d_gain: velocity gain (Minari: -1)
    :param waypoint_threshold: distance at which a waypoint counts as reached (Minari: 0.1)
    :param waypoint_jitter: waypoints past the first are cell centres minus ``U[0, jitter)`` per axis (Minari: 0.2),
        so that the paths spread a little; 0 for exact centres
    :param rng: the generator of the jitter (seeded by the caller, for reproducible data)
    """

    def __init__(
        self,
        maze: Any,
        p_gain: float = P_GAIN,
        d_gain: float = D_GAIN,
        waypoint_threshold: float = WAYPOINT_THRESHOLD,
        waypoint_jitter: float = WAYPOINT_JITTER,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.p_gain, self.d_gain = p_gain, d_gain
        super().__init__(maze, waypoint_threshold, waypoint_jitter, rng)

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """
        The action for one observation of the maze env.

        :param obs: the env's dict observation (``observation`` = position and velocity, ``achieved_goal``,
            ``desired_goal``)
        :return: float32 action in [-1, 1]
        """
        target = self.target(obs)
        position = np.asarray(obs["achieved_goal"], dtype=np.float64)
        velocity = np.asarray(obs["observation"], dtype=np.float64)[2:4]
        action = self.p_gain * (target - position) + self.d_gain * velocity
        return np.clip(action, -1.0, 1.0).astype(np.float32)


class MazeController(Protocol):
    """A data policy of a maze env with a per-episode state (:class:`WaypointController`, the ant's controller)."""

    def reset(self) -> None:
        """Start a new episode."""

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The action for one dict observation of the maze env."""


#: builds a maze env's controller from the env's ``Maze`` and the generator of its randomness (waypoint jitter)
ControllerFactory = Callable[[Any, np.random.Generator], MazeController]


def pd_controller(maze: Any, rng: np.random.Generator) -> WaypointController:
    """The PointMaze data policy, :class:`WaypointController` with Minari's settings (a :data:`ControllerFactory`).

    :param maze: the env's ``Maze``
    :param rng: the generator of the waypoint jitter
    """
    return WaypointController(maze, rng=rng)


def noisy_policy(controller: MazeController, noise_std: float, rng: np.random.Generator) -> Callable[[Any], np.ndarray]:
    """
    The data policy: the controller's action plus ``N(0, noise_std)`` per dimension, clipped to [-1, 1] (Minari's
    scripts add 0.5 on PointMaze, 0.2 on AntMaze).

    :param controller: the waypoint controller
    :param noise_std: standard deviation of the action noise (0: none)
    :param rng: the noise's generator
    """

    def act(obs: Any) -> np.ndarray:
        action = controller(obs)
        if noise_std > 0:
            action = action + rng.normal(scale=noise_std, size=action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    return act


def _check_steps(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"Expected a positive integer for {name}, got {value!r}")


def _controller_episodes(
    env: gym.Env,
    n_steps: int | None,
    n_episodes: int | None,
    seed: int,
    noise_std: float,
    make_controller: ControllerFactory = pd_controller,
    record_infos: bool = True,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Episodes of the (noisy) controller: episode ``i`` reset with ``seed + i``; the jitter and the noise from one
    generator seeded with ``seed``. Stops after ``n_episodes``, or at the end of the episode reaching ``n_steps``."""
    rng = np.random.default_rng(seed)
    controller = make_controller(env.unwrapped.maze, rng)  # type: ignore[attr-defined]
    policy = noisy_policy(controller, noise_std, rng)
    return collect_episodes(
        env,
        policy,
        n_steps=n_steps,
        n_episodes=n_episodes,
        seed=seed,
        progress=progress,
        record_infos=record_infos,
        on_episode_start=controller.reset,
    )


def goals_reached(episodes: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """
    Goals reached in each episode: its steps with ``success`` (with ``reset_target=True`` a new goal is drawn at once,
    at least 0.45 away, so each such step is one goal).

    :param episodes: episodes with ``infos["success"]`` (T + 1 rows, the reset's first)
    """
    return np.array([int(np.asarray(episode["infos"]["success"][1:]).sum()) for episode in episodes], dtype=np.int64)


@dataclass(frozen=True)
class SuccessRate:
    """The controller's success in the episodic task (``continuing_task=False``: an episode ends at its goal).

    :param n_episodes: episodes run
    :param successes: episodes that reached their goal before the time limit
    :param mean_steps_to_goal: mean length of the successful episodes (None when none succeeded)
    """

    n_episodes: int
    successes: int
    mean_steps_to_goal: float | None

    @property
    def rate(self) -> float:
        """The fraction of episodes that reached their goal."""
        return self.successes / self.n_episodes


def controller_success_rate(
    env_id: str,
    n_episodes: int = 100,
    seed: int = 0,
    noise_std: float = 0.0,
    evaluation_map: bool = True,
    make_controller: ControllerFactory = pd_controller,
) -> SuccessRate:
    """
    How often the controller reaches its goal in the episodic task (``continuing_task=False``: the episode terminates
    at the goal, or is truncated at the time limit).

    :param env_id: a PointMaze or AntMaze id
    :param n_episodes: episodes (reset seeds ``seed + i``)
    :param seed: the first reset's seed; also the seed of the jitter and noise
    :param noise_std: action noise (0: the noiseless controller of ``ref_max_score``; 0.5: the PointMaze data's)
    :param evaluation_map: Minari's evaluation map (fixed goal cell, :func:`evaluation_maze_map`); False: the
        registered map (goal and start both drawn among the free cells)
    :param make_controller: the controller (default: PointMaze's PD controller; AntMaze's:
        :func:`sb3_tap.collect.antmaze.ant_controller`)
    """
    _check_steps("n_episodes", n_episodes)
    spec = maze_spec(env_id)
    base = env_spec_of(spec.env_id)
    kwargs = {**base.kwargs, "continuing_task": False}
    if evaluation_map:
        kwargs["maze_map"] = evaluation_maze_map(env_id)
    env = gym.make(dataclasses.replace(base, kwargs=kwargs))
    try:
        episodes = _controller_episodes(env, None, n_episodes, seed, noise_std, make_controller, record_infos=False)
    finally:
        env.close()
    lengths = [len(episode["rewards"]) for episode in episodes if bool(episode["terminations"][-1])]
    return SuccessRate(n_episodes, len(lengths), float(np.mean(lengths)) if lengths else None)


def reference_scores(
    eval_spec: EnvSpec,
    n_episodes: int = REF_EPISODES,
    seed: int = 0,
    make_controller: ControllerFactory = pd_controller,
) -> tuple[float, float]:
    """
    ``(ref_min_score, ref_max_score)`` as Minari measures them for its maze datasets: the mean returns of a uniform
    random policy and of the noiseless controller, over ``n_episodes`` episodes of the evaluation env (the same seeded
    resets, ``seed + i``, for both).

    :param eval_spec: the evaluation env (:func:`evaluation_env_spec`)
    :param n_episodes: episodes of each policy
    :param seed: the first reset's seed
    :param make_controller: the controller (default: PointMaze's PD controller)
    """
    _check_steps("ref_episodes", n_episodes)
    env = gym.make(eval_spec)
    try:
        random_score = random_policy_score(env, n_episodes, seed)
        controller_episodes = _controller_episodes(env, None, n_episodes, seed, 0.0, make_controller, record_infos=False)
        controller_score = mean_return(controller_episodes)
    finally:
        env.close()
    return random_score, controller_score


@dataclass(frozen=True)
class MazeCollection:
    """What :func:`generate_maze_dataset` wrote and measured.

    :param dataset: the written dataset
    :param seconds: wall time of the whole generation (data, reference scores, writing)
    :param collect_seconds: wall time of the data collection alone
    :param goals_per_episode: goals reached in each episode of the data
    :param ref_min_score: the random policy's mean return in the evaluation env
    :param ref_max_score: the noiseless controller's
    """

    dataset: MinariDataset
    seconds: float
    collect_seconds: float
    goals_per_episode: np.ndarray
    ref_min_score: float
    ref_max_score: float


@dataclass(frozen=True)
class DataPolicy:
    """The data policy of a maze collector, and the words its datasets' metadata say about it.

    :param make_controller: builds the noiseless controller of one env
    :param algorithm_name: the metadata's ``algorithm_name``
    :param controller: what the controller is, for the description (a phrase: "a PD controller (...) toward the
        waypoints of a Q-iteration planner on the maze grid")
    :param module: the module that made the data, for the description
    """

    make_controller: ControllerFactory
    algorithm_name: str
    controller: str
    module: str


#: PointMaze's data policy (Minari's)
PD_DATA_POLICY = DataPolicy(
    pd_controller,
    "QIteration+PD waypoint controller (sb3_tap.collect.maze)",
    f"a PD controller (p {P_GAIN}, d {D_GAIN}, clipped to [-1, 1]) toward the waypoints of a Q-iteration planner on the "
    "maze grid",
    "sb3_tap.collect.maze",
)


class MazeOptions(TypedDict, total=False):
    """The keyword options of :func:`generate_maze_dataset` (documented there, with their defaults), typed once for the
    per-agent collectors that pass them on (:func:`generate_pointmaze_dataset`,
    :func:`sb3_tap.collect.antmaze.generate_antmaze_dataset`) instead of each repeating the list."""

    namespace: str
    noise_std: float
    ref_episodes: int
    max_episode_steps: int | None
    overwrite: bool
    progress_bar: bool
    verbose: int


def _description(
    env_id: str, spec: EnvSpec, steps: int, seed: int, noise_std: float, ref_episodes: int, policy: DataPolicy
) -> str:
    agent = maze_spec(env_id).agent
    return (
        f"{env_id} (continuing_task=True, reset_target=True: a new goal at each reached one; episodes end at the "
        f"{spec.max_episode_steps}-step time limit) driven by {policy.controller}, N(0, {noise_std}) noise on the "
        f"actions; {steps} steps requested (the last episode completed), seed {seed}, made by {policy.module} as "
        f"Minari's D4RL/{agent} datasets are. ref_min_score / ref_max_score: mean returns of a uniform random policy / "
        f"the noiseless controller over {ref_episodes} episodes of the evaluation env (fixed goal cell, "
        "reset_target=False), as Minari's."
    )


def generate_maze_dataset(
    env_id: str,
    policy: DataPolicy,
    dataset_id: str | None = None,
    steps: int = DEFAULT_STEPS,
    seed: int = 0,
    dense: bool = False,
    *,
    namespace: str = DEFAULT_NAMESPACE,
    noise_std: float = NOISE_STD,
    ref_episodes: int = REF_EPISODES,
    max_episode_steps: int | None = None,
    overwrite: bool = False,
    progress_bar: bool = False,
    verbose: int = 0,
) -> MazeCollection:
    """
    Write a maze dataset of a noisy waypoint controller (the protocol is in the module docstring; AntMaze's in
    :mod:`sb3_tap.collect.antmaze`): :func:`generate_pointmaze_dataset` and
    :func:`sb3_tap.collect.antmaze.generate_antmaze_dataset` are this with their data policies.

    :param env_id: a PointMaze or AntMaze id (a ``*Dense-*`` id implies ``dense``)
    :param policy: the data policy (its controller, and what the metadata say of it)
    :param dataset_id: the Minari id (default :func:`maze_dataset_id`: ``NAMESPACE/AGENT/MAZE[-dense]-v0``)
    :param steps: steps to collect; the last episode is completed, so up to one episode more
    :param seed: the seed of everything: episode ``i`` is reset with ``seed + i``; the noise and the waypoint jitter
        come from one generator seeded with ``seed``; the reference episodes use ``seed + 1_000_000 + i``
    :param dense: the dense reward variant (``exp(-distance)``; the ``*Dense-*`` env)
    :param namespace: Minari namespace of the default id
    :param noise_std: standard deviation of the action noise (Minari: 0.5 on PointMaze, 0.2 on AntMaze)
    :param ref_episodes: episodes of each reference policy (Minari: 100)
    :param max_episode_steps: another episode length (default: the env's time limit); recorded in the dataset's env
        spec
    :param overwrite: replace a dataset with this id
    :param progress_bar: a tqdm bar of the collected steps
    :param verbose: 1 prints what was written
    :return: the dataset and the figures measured
    :raises ValueError: for an unknown maze or a non-positive number of steps, before anything runs
    """
    maze_spec(env_id)
    _check_steps("steps", steps)
    _check_steps("ref_episodes", ref_episodes)
    if max_episode_steps is not None:
        _check_steps("max_episode_steps", max_episode_steps)
    if noise_std < 0:
        raise ValueError(f"Expected a non-negative noise_std, got {noise_std}")
    dataset_id = dataset_id or maze_dataset_id(env_id, dense, namespace)
    spec = collection_env_spec(env_id, dense, max_episode_steps)
    eval_spec = evaluation_env_spec(env_id, dense)

    start = time.perf_counter()
    env = gym.make(spec)
    try:
        episodes = _controller_episodes(env, steps, None, seed, noise_std, policy.make_controller, progress=progress_bar)
    finally:
        env.close()
    collect_seconds = time.perf_counter() - start
    ref_min_score, ref_max_score = reference_scores(eval_spec, ref_episodes, seed + REF_SEED_OFFSET, policy.make_controller)
    dataset = write_dataset(
        dataset_id,
        episodes,
        spec,
        eval_env=eval_spec,
        ref_min_score=ref_min_score,
        ref_max_score=ref_max_score,
        algorithm_name=policy.algorithm_name,
        description=_description(spec.id, spec, steps, seed, noise_std, ref_episodes, policy),
        overwrite=overwrite,
    )
    seconds = time.perf_counter() - start
    goals = goals_reached(episodes)
    if verbose:
        print(
            f"wrote {dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps in {seconds:.1f} s "
            f"(collection {collect_seconds:.1f} s); goals reached per episode {goals.mean():.2f}; ref_min_score "
            f"{ref_min_score:.2f}, ref_max_score {ref_max_score:.2f}"
        )
    return MazeCollection(dataset, seconds, collect_seconds, goals, ref_min_score, ref_max_score)


def generate_pointmaze_dataset(
    env_id: str,
    dataset_id: str | None = None,
    steps: int = DEFAULT_STEPS,
    seed: int = 0,
    dense: bool = False,
    **options: Unpack[MazeOptions],
) -> MazeCollection:
    """
    Write a PointMaze dataset of the noisy waypoint controller (the protocol is in the module docstring):
    :func:`generate_maze_dataset` with the PD controller.

    :param env_id: ``PointMaze_UMaze-v3``, ``PointMaze_Medium-v3`` or ``PointMaze_Large-v3`` (a ``*Dense-v3`` id
        implies ``dense``)
    :param dataset_id: the Minari id (default :func:`maze_dataset_id`: ``NAMESPACE/pointmaze/umaze[-dense]-v0``)
    :param steps: steps to collect (the last episode completed)
    :param seed: the seed of everything (how: :func:`generate_maze_dataset`)
    :param dense: the dense reward variant (``exp(-distance)``; the ``*Dense-v3`` env)
    :param options: keyword only, :func:`generate_maze_dataset`'s (:class:`MazeOptions`): ``namespace``,
        ``noise_std`` (default 0.5, Minari's), ``ref_episodes``, ``max_episode_steps`` (default the env's time limit,
        UMaze 300, Medium 600, Large 800), ``overwrite``, ``progress_bar``, ``verbose``
    :return: the dataset and the figures measured
    :raises ValueError: for a maze that is not a PointMaze one or a non-positive number of steps, before anything runs
    """
    if maze_spec(env_id).agent != "pointmaze":
        raise ValueError(
            f"Expected a PointMaze env, one of {list(MAZES)}, got {env_id!r} (AntMaze: "
            "sb3_tap.collect.antmaze.generate_antmaze_dataset, with a goal-reaching ant policy)"
        )
    return generate_maze_dataset(env_id, PD_DATA_POLICY, dataset_id, steps, seed, dense, **options)
