"""What counts as a changed setting between a run's saved ``config.yml`` and what the files now give it."""

from __future__ import annotations

import dataclasses
from inspect import signature
from typing import Any

import pytest
from tiny_models import TINY_SETTINGS, tiny_settings

from sb3_tap.baselines import CQL
from sb3_tap.baselines.cql import CQLPolicy
from sb3_tap.baselines.tt import TTPolicy
from sb3_tap.tap.policies import TAPPolicy
from sb3_tap.zoo.registry import ALGOS, get_algo_class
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
    # CQL hands its policy actor_learning_rate from its own setting: left out of policy_kwargs, it is CQL's value, which
    # the policy's default does not stand for, so naming it in the files is a change
    policy_default = signature(CQLPolicy.__init__).parameters["actor_learning_rate"].default
    assert "policy_kwargs.actor_learning_rate" not in default_settings("cql")
    assert changed_settings({}, {"policy_kwargs": {"actor_learning_rate": 3 * policy_default}}, "cql") == [
        "policy_kwargs.actor_learning_rate"
    ]
    assert changed_settings({}, {"policy_kwargs": {"n_critics": 2}}, "cql") == []  # an ordinary policy argument


def test_a_key_without_a_default_on_one_side_differs() -> None:
    assert setting_differences({"n_timesteps": 10}, {}, "tap") == {"n_timesteps": (10, MISSING)}
    assert setting_differences({}, {"termination_oversampling": 1.0}) == {"termination_oversampling": (MISSING, 1.0)}
    assert setting_differences({}, {"termination_oversampling": 1.0}, "tap") == {}


def test_yaml_spellings_compare_as_the_constructor_receives_them() -> None:
    assert changed_settings({}, {"policy_kwargs": {"activation_fn": "relu"}}, "iql") == []  # ReLU is IQLPolicy's default
    assert changed_settings({}, {"policy_kwargs": {"activation_fn": "tanh"}}, "iql") == ["policy_kwargs.activation_fn"]


def test_defaults_of_the_base_class_count_too() -> None:
    # reward_bias is a setting CQL passes on to OfflineAlgorithm through **kwargs
    assert "reward_bias" not in signature(CQL.__init__).parameters
    assert changed_settings({}, {"reward_bias": 0.0}, "cql") == []
    assert changed_settings({}, {"reward_bias": -1.0}, "cql") == ["reward_bias"]


def test_changing_a_returned_default_does_not_change_the_next_answer() -> None:
    defaults = default_settings("tap")
    defaults["policy_kwargs.betas"].append(0.5)
    assert default_settings("tap")["policy_kwargs.betas"] == [0.9, 0.95]


def test_planning_settings_in_policy_kwargs_take_the_policys_default() -> None:
    default_beam = signature(TTPolicy.__init__).parameters["beam_width"].default
    saved = {"policy_kwargs": {"n_layer": 2}}
    assert planning_changes("tt", saved, {"policy_kwargs": {"n_layer": 2, "beam_width": default_beam}}) == {}
    assert planning_changes("tt", saved, {"policy_kwargs": {"n_layer": 2, "beam_width": default_beam + 1}}) == {
        "beam_width": default_beam + 1
    }


@pytest.mark.parametrize("algo", ["tap", "tt"])
def test_the_zoo_default_of_every_planning_setting_is_the_planners(algo: str) -> None:
    # replan fills a planning setting the files no longer give with the zoo's default: the planner must plan with it
    algo_class = get_algo_class(algo)
    policy_class = algo_class.policy_aliases["MlpPolicy"]
    fields = {field.name: field.default for field in dataclasses.fields(policy_class.planning_config_class)}
    parameters = signature(policy_class.__init__).parameters
    defaults = default_settings(algo)
    compared = 0
    for name in algo_class.planning_settings:
        zoo = defaults.get(name, defaults.get(f"policy_kwargs.{name}", MISSING))
        planner = fields.get(name, dataclasses.MISSING)
        if planner is dataclasses.MISSING:
            planner = parameters[name].default  # a planning extra: the policy constructor's
        if zoo is not MISSING:
            assert zoo == planner, f"{algo} {name}: the zoo's default {zoo!r}, the planner's {planner!r}"
            compared += 1
    assert compared >= len(algo_class.planning_settings) - 1


@pytest.mark.parametrize("name", sorted(ALGOS))
def test_every_algorithm_declares_the_policy_arguments_it_sets_itself(name: str, tiny_dataset_id: str) -> None:
    # settings_diff treats a policy_kwargs entry left out as the policy's default unless the algorithm names it in
    # policy_arguments: an argument _make_policy sets and does not declare would make a real change look like none
    algorithm = get_algo_class(name)
    assert algorithm in TINY_SETTINGS, f"tests/tiny_models.py has no tiny settings for {name}"
    # CQL hands the policy initial_ent_coef only for a fixed entropy coefficient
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
