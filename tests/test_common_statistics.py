"""The one mean ± s.e. definition the callbacks, the zoo's tables and the benchmark scripts share."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_tap.common.statistics import format_mean_se, mean_se, standard_error


def test_standard_error_is_the_sample_std_over_the_root_of_the_count() -> None:
    values = [1.0, 2.0, 4.0, 7.0]
    assert standard_error(values) == pytest.approx(np.std(values, ddof=1) / 2.0)
    assert standard_error([3.0]) == 0.0 and standard_error([]) == 0.0


def test_a_single_value_has_a_mean_and_no_error() -> None:
    assert mean_se([5.0]) == (5.0, None)
    mean, se = mean_se([1.0, 3.0])
    assert mean == 2.0 and se is not None and math.isclose(se, 1.0)
    with pytest.raises(ValueError, match="at least one value"):
        mean_se([])


def test_format_shows_the_error_only_where_there_is_one() -> None:
    assert format_mean_se([1.0, 3.0]) == "2.0 ± 1.0"
    assert format_mean_se([2.345]) == "2.3"
    assert format_mean_se([0.1234, 0.1234], digits=2) == "0.12 ± 0.00"
