"""Where each part of a step lies in a token: one :class:`TokenLayout` that every user of a column asks.

TAP's step tokens are ``[s, a, r, V, flag]`` (:mod:`sb3_tap.data.windows`); the Trajectory Transformer's transitions
are the same without the flag, ``[s, a, r, V]``::

    columns [0, S)           observation
    columns [S, S + A)       action
    column  S + A            reward
    column  S + A + 1        value (discounted reward-to-go, excluding the current reward)
    column  S + A + 2        past-end flag (TAP only)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The parts of a token, in column order.
PARTS = ("observation", "action", "reward", "value", "flag")


@dataclass(frozen=True)
class TokenLayout:
    """Columns of the parts of a step token.

    :param observation_dim: S, flattened observation size
    :param action_dim: A, action size
    :param has_flag: whether the token ends with the past-end flag (TAP: True; TT's transitions: False)
    """

    observation_dim: int
    action_dim: int
    has_flag: bool = True

    def __post_init__(self) -> None:
        for name in ("observation_dim", "action_dim"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")

    @property
    def token_dim(self) -> int:
        """Columns of a token: S + A + 3 with the flag, S + A + 2 without."""
        return self.observation_dim + self.action_dim + (3 if self.has_flag else 2)

    @property
    def reward_column(self) -> int:
        return self.observation_dim + self.action_dim

    @property
    def value_column(self) -> int:
        return self.reward_column + 1

    @property
    def flag_column(self) -> int:
        if not self.has_flag:
            raise ValueError("this token layout has no flag column (has_flag=False)")
        return self.reward_column + 2

    @property
    def observation(self) -> slice:
        return slice(0, self.observation_dim)

    @property
    def action(self) -> slice:
        return slice(self.observation_dim, self.reward_column)

    @property
    def reward(self) -> slice:
        """The reward column as a slice (keeps a trailing dimension of 1)."""
        return slice(self.reward_column, self.reward_column + 1)

    @property
    def value(self) -> slice:
        """The value column as a slice."""
        return slice(self.value_column, self.value_column + 1)

    @property
    def flag(self) -> slice:
        """The flag column as a slice."""
        return slice(self.flag_column, self.flag_column + 1)

    @property
    def objective_columns(self) -> list[int]:
        """The columns a planner scores with: reward, value and (with a flag) the flag."""
        columns = [self.reward_column, self.value_column]
        return [*columns, self.flag_column] if self.has_flag else columns

    def slices(self) -> dict[str, slice]:
        """Part name -> its columns, for every part of this layout (``observation``, ``action``, ``reward``, ...)."""
        parts = PARTS if self.has_flag else PARTS[:-1]
        return {name: getattr(self, name) for name in parts}

    def join(
        self, observation: np.ndarray, action: np.ndarray, reward: float, value: float, flag: float | None = None
    ) -> np.ndarray:
        """One token-sized vector (e.g. per-column statistics) from its parts, in column order.

        :param observation: (S,) values of the observation columns
        :param action: (A,) values of the action columns
        :param reward: the reward column's value
        :param value: the value column's value
        :param flag: the flag column's value (layouts with a flag only)
        :raises ValueError: when a part has the wrong size, or ``flag`` is given or missing against ``has_flag``
        """
        observation, action = np.asarray(observation).reshape(-1), np.asarray(action).reshape(-1)
        if observation.shape != (self.observation_dim,) or action.shape != (self.action_dim,):
            raise ValueError(
                f"expected an observation of {self.observation_dim} and an action of {self.action_dim} values, "
                f"got {observation.size} and {action.size}"
            )
        if (flag is None) == self.has_flag:
            raise ValueError(f"expected a flag value exactly when the layout has a flag (has_flag={self.has_flag})")
        tail = [reward, value] if flag is None else [reward, value, flag]
        return np.concatenate([observation, action, np.asarray(tail, dtype=np.result_type(observation, action))])
