"""One settings object per planner, one set_planning, the same names for the same knobs, the old spellings still read.

TAP and TT both call the expansion factor E ``expansion``; TT's former ``n_expand`` is a deprecated alias wherever a
user may have written it (TTPolicy / policy_kwargs, set_planning, load, saved model files).
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

from sb3_tap.baselines.tt import TT, TTPolicy
from sb3_tap.common.policies import PlanningState
from sb3_tap.tap import TAP, PlannerConfig, TAPPolicy
from tests.tiny_models import tiny_settings

BENCHMARK_MODEL = Path(__file__).resolve().parents[1] / "benchmarks" / "models" / "tap_hopper_medium_cpu.zip"
TT_TINY = dict(n_embd=16, n_layer=1, n_head=2, n_bins=12, dropout=0.0, sequence_length=4, max_context_transitions=3)


def spaces_4_2() -> tuple[spaces.Box, spaces.Box]:
    return spaces.Box(-np.inf, np.inf, (4,), np.float32), spaces.Box(-1.0, 1.0, (2,), np.float32)


def test_tap_and_tt_name_the_expansion_factor_alike() -> None:
    assert "expansion" in TAP.planning_settings and "expansion" in TT.planning_settings
    assert "n_expand" not in TAP.planning_settings + TT.planning_settings
    assert {field.name for field in dataclasses.fields(PlannerConfig)} >= {"horizon", "beam_width", "expansion"}


def test_the_algorithm_and_its_policy_hold_one_settings_object(tiny_dataset_id: str) -> None:
    model = TAP("MlpPolicy", tiny_dataset_id, **tiny_settings(TAP))
    assert model.planning is model.policy.planning
    model.set_planning(beam_width=3, replan_every=2, planning_seed=5)
    assert model.planning is model.policy.planning and model.planning.beam_width == 3
    assert (model.replan_every, model.planning_seed) == (2, 5)
    assert model._planning_state is model.policy.planning_state  # what save() writes is the policy's own state
    assert model._planning_state == PlanningState(model.planning, {"replan_every": 2, "planning_seed": 5})


def test_tt_n_expand_is_a_deprecated_alias_of_expansion(tiny_dataset_id: str, tmp_path: Path) -> None:
    with pytest.warns(DeprecationWarning, match="n_expand is deprecated, use expansion"):
        policy = TTPolicy(*spaces_4_2(), lambda _: 1e-3, **TT_TINY, n_expand=3, horizon=2)
    assert policy.planning.expansion == 3
    with pytest.warns(DeprecationWarning, match="n_expand is deprecated, use expansion"):
        model = TT("MlpPolicy", tiny_dataset_id, policy_kwargs={**TT_TINY, "horizon": 2, "n_expand": 3}, seed=0)
    assert model.planning.expansion == 3
    with pytest.warns(DeprecationWarning, match="planning setting n_expand is deprecated, use expansion"):
        model.set_planning(n_expand=2)
    assert model.planning.expansion == 2
    with pytest.raises(ValueError, match="n_expand is the deprecated name of expansion: expected one of them, got both"):
        model.set_planning(n_expand=2, expansion=3)
    model.save(tmp_path / "tt.zip")
    with pytest.warns(DeprecationWarning, match="n_expand is deprecated"):
        loaded = TT.load(tmp_path / "tt.zip", n_expand=4)
    assert loaded.planning.expansion == 4


def test_a_tt_file_from_before_the_rename_loads_and_plans_as_saved(tiny_dataset_id: str, tmp_path: Path) -> None:
    """TT files of earlier versions keep their planning settings in policy_kwargs, n_expand included."""
    model = TT("MlpPolicy", tiny_dataset_id, policy_kwargs={**TT_TINY, "horizon": 2, "expansion": 3}, seed=0)
    observations = np.random.default_rng(0).normal(scale=0.1, size=(2, 4)).astype(np.float32)
    actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "tt.zip")
    with zipfile.ZipFile(tmp_path / "tt.zip") as source, zipfile.ZipFile(tmp_path / "old.zip", "w") as target:
        for item in source.infolist():
            content = source.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                del data["_planning_state"]
                kwargs = data["policy_kwargs"]
                kwargs["n_expand"] = kwargs.pop("expansion")
                content = json.dumps(data).encode()
            target.writestr(item, content)
    with pytest.warns(DeprecationWarning, match="n_expand is deprecated"):
        old = TT.load(tmp_path / "old.zip")
    assert old.planning == model.planning
    np.testing.assert_array_equal(old.predict(observations, deterministic=True)[0], actions)


def test_deprecated_tap_names_warn_and_still_work() -> None:
    config = PlannerConfig(horizon=6, beam_width=2, expansion=2)
    with pytest.warns(DeprecationWarning, match=r"TAPPolicy\(planner=...\) is deprecated, use planning="):
        policy = TAPPolicy(
            *spaces_4_2(),
            lambda _: 1e-3,
            n_layer=1,
            n_head=2,
            n_embd=16,
            code_dim=8,
            n_codes=8,
            sequence_length=6,
            planner=config,
        )
    assert policy.planning is config
    with pytest.warns(DeprecationWarning, match="planner_config is deprecated, use planning"):
        assert policy.planner_config is config
    with pytest.raises(ValueError, match="planner is the deprecated name of planning"):
        TAPPolicy(*spaces_4_2(), lambda _: 1e-3, planning=config, planner=config)


@pytest.mark.skipif(not BENCHMARK_MODEL.is_file(), reason="no committed benchmark model")
def test_the_committed_benchmark_model_keeps_its_saved_planning_settings() -> None:
    """Saved before the policy held the settings: the algorithm's planner_config, replan_every and planning_seed."""
    with zipfile.ZipFile(BENCHMARK_MODEL) as archive:
        saved = json.loads(archive.read("data"))
    assert "planner_config" in saved and "_planning_state" not in saved  # the old layout
    model = TAP.load(BENCHMARK_MODEL, device="cpu")
    loaded, saved_fields = dataclasses.asdict(model.planning), saved["planner_config"]["fields"]
    assert {name: loaded[name] for name in saved_fields} == saved_fields
    # settings added after the model was saved take their defaults, the behaviour the model was saved with
    defaults = dataclasses.asdict(PlannerConfig())
    assert {name: value for name, value in loaded.items() if name not in saved_fields} == {
        name: defaults[name] for name in loaded if name not in saved_fields
    }
    assert (model.replan_every, model.planning_seed) == (saved["replan_every"], saved["planning_seed"])
    assert "planner_config" not in vars(model)
    with pytest.warns(DeprecationWarning, match="TAP.planner_config is deprecated"):
        assert model.planner_config is model.planning
