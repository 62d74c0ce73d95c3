"""What counts as a changed setting between a run's saved ``config.yml`` and what the files now give it."""

from __future__ import annotations

from inspect import signature
from typing import Any

import pytest
from tiny_models import TINY_SETTINGS, tiny_settings

from sb3_tap.baselines import CQL
from sb3_tap.baselines.cql import CQLPolicy
from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.tap.policies import TAPPolicy
from sb3_tap.zoo.replan import planning_changes
from sb3_tap.zoo.settings_diff import MISSING, default_settings, setting_differences
from sb3_tap.zoo.train import changed_settings


def test_a_policy_kwargs_entry_now_set_to_the_policys_default_is_no_change() -> None:
    saved = {"batch_size": 32, "policy_kwargs": {"n_layer": 3}}
    assert default_settings("tap")["policy_kwargs.dropout"] == signature(TAPPolicy.__init__).parameters["dropout"].default
    assert changed_settings(saved, {**saved, "policy_kwargs": {"n_layer": 3, "dropout": 0.1}}, "tap") == []
    assert changed_settings(saved, {**saved, "policy_kwargs": {"n_layer": 3, "dropout": 0.0}}, "tap") == [
        "policy_kwargs.dropout"
    ]
    # entry by entry: the other entries of policy_kwargs are not reported
    assert setting_differences(saved, {**saved, "policy_kwargs": {"n_layer": 4}}, "tap") == {"policy_kwargs.n_layer": (3, 4)}


def test_a_policy_argument_the_algorithm_sets_itself_has_no_policy_default() -> None:
    # CQL hands its policy actor_learning_rate from its own setting: left out of policy_kwargs, it is CQL's value, so
    # naming the policy's default in the files is a change
    policy_default = signature(CQLPolicy.__init__).parameters["actor_learning_rate"].default
    assert "policy_kwargs.actor_learning_rate" not in default_settings("cql")
    assert changed_settings({}, {"policy_kwargs": {"actor_learning_rate": policy_default}}, "cql") == [
        "policy_kwargs.actor_learning_rate"
    ]
    assert changed_settings({}, {"policy_kwargs": {"n_critics": 2}}, "cql") == []  # an ordinary policy argument


def test_a_key_without_a_default_on_one_side_differs() -> None:
    assert setting_differences({"n_timesteps": 10}, {}, "tap") == {"n_timesteps": (10, MISSING)}
    assert setting_differences({}, {"termination_oversampling": 1.0}) == {"termination_oversampling": (MISSING, 1.0)}
    assert setting_differences({}, {"termination_oversampling": 1.0}, "tap") == {}


def test_a_removed_planning_setting_reports_the_default_it_now_gets() -> None:
    saved = {"batch_size": 32, "ood_threshold": "horizon"}
    assert planning_changes("tap", saved, {"batch_size": 32}) == {"ood_threshold": "cumulative"}


@pytest.mark.parametrize("algorithm", list(TINY_SETTINGS), ids=lambda cls: cls.__name__)
def test_every_algorithm_declares_the_policy_arguments_it_sets_itself(
    algorithm: type[OfflineAlgorithm], tiny_dataset_id: str
) -> None:
    # settings_diff treats a policy_kwargs entry left out as the policy's default unless the algorithm names it in
    # policy_arguments: an argument _make_policy sets and does not declare would make a real change look like none
    settings = tiny_settings(algorithm, ent_coef=0.5) if algorithm is CQL else tiny_settings(algorithm)
    model = algorithm("MlpPolicy", tiny_dataset_id, **settings)
    passed: dict[str, Any] = {}
    policy_class = model.policy_class

    def record(*args: Any, **kwargs: Any) -> Any:
        passed.update(kwargs)
        return policy_class(*args, **kwargs)

    model.policy_class = record  # type: ignore[assignment]
    model._make_policy()
    own = set(passed) - set(model.policy_kwargs)
    assert own <= set(algorithm.policy_arguments), f"{algorithm.__name__} sets {sorted(own)} itself"
