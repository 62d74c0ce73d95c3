"""The token layout: one object that knows where each part of a step lies."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_tap.data import TokenLayout, token_slices


def test_tap_layout_puts_reward_value_and_flag_after_state_and_action() -> None:
    layout = TokenLayout(observation_dim=11, action_dim=3)
    assert layout.token_dim == 17
    assert (layout.reward_column, layout.value_column, layout.flag_column) == (14, 15, 16)
    assert layout.observation == slice(0, 11) and layout.action == slice(11, 14)
    assert layout.objective_columns == [14, 15, 16]
    assert layout.slices() == token_slices(11, 3)


def test_transition_layout_without_flag_has_no_flag_column() -> None:
    layout = TokenLayout(4, 2, has_flag=False)
    assert layout.token_dim == 8
    assert layout.objective_columns == [6, 7]
    assert list(layout.slices()) == ["observation", "action", "reward", "value"]
    with pytest.raises(ValueError, match="no flag column"):
        _ = layout.flag_column


def test_join_places_each_part_in_its_columns() -> None:
    layout = TokenLayout(2, 1)
    token = layout.join(np.array([1.0, 2.0]), np.array([3.0]), 4.0, 5.0, flag=6.0)
    np.testing.assert_array_equal(token, [1, 2, 3, 4, 5, 6])
    assert token[layout.value_column] == 5.0
    with pytest.raises(ValueError, match="expected an observation of 2 and an action of 1 values, got 3 and 1"):
        layout.join(np.zeros(3), np.zeros(1), 0.0, 0.0, flag=0.0)
    with pytest.raises(ValueError, match="expected a flag value"):
        layout.join(np.zeros(2), np.zeros(1), 0.0, 0.0)


@pytest.mark.parametrize("bad", [0, -1, 2.0, True])
def test_layout_refuses_sizes_that_are_not_positive_integers(bad: object) -> None:
    with pytest.raises(ValueError, match="observation_dim must be a positive integer"):
        TokenLayout(bad, 1)  # type: ignore[arg-type]
