"""``sb3-tap evaluate``'s convention: the final model on env seeds from 0, one report per evaluation, a printed command
that gives the same figure again, and no report replaced unless asked."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from sb3_tap.zoo.__main__ import main


@pytest.fixture
def bc_run(tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    argv = ["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--log-folder", str(tmp_path), "--seed", "0",
            "-n", "3", "--no-progress", "-params", "eval_episodes:1", "checkpoint_freq:0", "log_interval:0",
            "policy_kwargs:dict(net_arch=[8])", "batch_size:16"]  # fmt: skip
    assert main(argv) == 0
    (run,) = (tmp_path / "bc").iterdir()
    out = capsys.readouterr().out
    assert "last training-time evaluation" in out and "env seeds from 10000" in out  # labelled as a learning-curve point
    assert f"the run's score (final model, env seeds from 0): sb3-tap evaluate --path {run}" in out
    return run


def evaluate(run: Path, *extra: str) -> int:
    return main(["evaluate", "--path", str(run), "--episodes", "2", "--n-envs", "1", "--no-progress", *extra])


def test_each_evaluation_writes_its_own_report_and_keeps_the_others(bc_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert evaluate(bc_run) == 0 and evaluate(bc_run, "--seed", "1") == 0 and evaluate(bc_run, "--model", "best") == 0
    names = sorted(path.name for path in bc_run.glob("evaluation_*.json"))
    assert names == ["evaluation_best_seed0_2ep_1envs.json", "evaluation_final_seed0_2ep_1envs.json",
                     "evaluation_final_seed1_2ep_1envs.json"]  # fmt: skip
    first = bc_run / "evaluation_final_seed0_2ep_1envs.json"
    before = first.read_text()
    capsys.readouterr()
    assert evaluate(bc_run) == 2  # the same evaluation again: refused before any episode
    assert f"{first} exists" in capsys.readouterr().err and first.read_text() == before
    assert evaluate(bc_run, "--overwrite") == 0


def test_printed_command_reproduces_the_figure(bc_run: Path) -> None:
    assert evaluate(bc_run, "--seed", "3") == 0
    report_file = bc_run / "evaluation_final_seed3_2ep_1envs.json"
    report = json.loads(report_file.read_text())
    command = shlex.split(report["command"])
    assert command[:2] == ["sb3-tap", "evaluate"] and "--seed" in command
    assert main([*command[1:], "--no-progress", "--overwrite"]) == 0
    again = json.loads(report_file.read_text())
    assert again["returns"] == report["returns"] and again["normalized_score"] == report["normalized_score"]


def test_quickstart_prints_the_command_that_gives_its_score_again(
    tiny_dataset_id: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import os
    import shutil

    from minari.storage.datasets_root_dir import get_dataset_path

    from sb3_tap.zoo import quickstart

    # the quick start on the tiny dataset (its own collection step is the slow part, and tested in test_collect.py)
    monkeypatch.setattr(quickstart, "dataset_id", lambda name: tiny_dataset_id)
    monkeypatch.setattr(quickstart, "collect", lambda seed, work_dir=None: None)
    shutil.copytree(get_dataset_path(tiny_dataset_id), tmp_path / "datasets" / tiny_dataset_id)
    monkeypatch.setenv("MINARI_DATASETS_PATH", os.environ["MINARI_DATASETS_PATH"])  # quickstart sets it; restored after
    params = [
        "n_timesteps:4",
        "eval_episodes:2",
        "n_envs:2",
        "policy_kwargs.beam_width:2",
        "policy_kwargs.horizon:3",
        "checkpoint_freq:0",
    ]
    report = quickstart.quickstart(tmp_path, params=params)
    out = capsys.readouterr().out
    assert f"TAP normalised score on {tiny_dataset_id}: {report['normalized_score']['mean']:.1f}" in out
    (line,) = [line for line in out.splitlines() if "this figure again" in line]
    command = shlex.split(line.split(": ", 1)[1])
    assert command[:2] == ["sb3-tap", "evaluate"] and command[-1] == "--overwrite"
    assert main([*command[1:], "--no-progress"]) == 0
    again = json.loads(Path(report["report_file"]).read_text())
    assert again["returns"] == report["returns"] and again["seed"] == 0 and again["model_label"] == "final"


#: The step of every episode on which the success wrapper reports success: episodes at least this long succeed.
SUCCESS_STEP = 6


@pytest.fixture
def bc_success_run(tiny_dataset_id: str, tmp_path: Path) -> Path:
    """A BC run whose evaluation env reports ``success`` on every step, true on step ``SUCCESS_STEP`` of each episode."""
    wrapper = f"env_wrapper:{{'tiny_models.SuccessOnSteps': {{'steps': [{SUCCESS_STEP}]}}}}"
    argv = ["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--log-folder", str(tmp_path / "success"),
            "--seed", "0", "-n", "3", "--no-progress", "-params", "eval_episodes:4", "n_envs:2", "checkpoint_freq:0",
            "log_interval:0", "policy_kwargs:dict(net_arch=[8])", "batch_size:16", wrapper]  # fmt: skip
    assert main(argv) == 0
    (run,) = (tmp_path / "success" / "bc").iterdir()
    return run


def test_success_rate_in_result_report_and_printed_lines(bc_success_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np

    from sb3_tap.common.statistics import standard_error

    final = json.loads((bc_success_run / "result.json").read_text())["final"]
    with np.load(bc_success_run / "evaluations.npz") as data:
        lengths, successes = data["ep_lengths"][-1].tolist(), data["successes"][-1].tolist()
    assert successes == [length >= SUCCESS_STEP for length in lengths]
    assert final["success_rate"] == pytest.approx(np.mean(successes))
    assert final["success_rate_se"] == pytest.approx(standard_error(successes))

    capsys.readouterr()
    assert main(["evaluate", "--path", str(bc_success_run), "--episodes", "5", "--n-envs", "2", "--no-progress"]) == 0
    out = capsys.readouterr().out
    report = json.loads((bc_success_run / "evaluation_final_seed0_5ep_2envs.json").read_text())
    assert report["successes"] == [length >= SUCCESS_STEP for length in report["lengths"]]
    assert 0 < sum(report["successes"]) < 5  # some episodes reach the step, some end before it
    assert report["success_rate"] == {"mean": pytest.approx(np.mean(report["successes"])),
                                      "se": pytest.approx(standard_error(report["successes"]))}  # fmt: skip
    rate = report["success_rate"]
    line = f"success rate: {100 * rate['mean']:.1f}% +- {100 * rate['se']:.1f}% (s.e.; {sum(report['successes'])} of 5"
    assert line in out


def test_result_json_keeps_the_datasets_own_score(bc_run: Path, tiny_dataset_id: str) -> None:
    import numpy as np

    from sb3_tap.data import load_episodes, normalized_score

    episodes = load_episodes(tiny_dataset_id)
    dataset_score = float(np.mean(normalized_score(tiny_dataset_id, episodes.episode_returns())))
    assert json.loads((bc_run / "result.json").read_text())["dataset_score"] == pytest.approx(dataset_score)


def test_an_env_without_success_reports_has_no_success_rate(bc_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "success_rate" not in json.loads((bc_run / "result.json").read_text())["final"]
    capsys.readouterr()
    assert evaluate(bc_run) == 0
    out = capsys.readouterr().out
    report = json.loads((bc_run / "evaluation_final_seed0_2ep_1envs.json").read_text())
    assert "success_rate" not in report and "successes" not in report and "success rate" not in out
    assert "normalized score: " in out  # the score line is still there


def test_run_episodes_counts_success_like_evaluate_policy() -> None:
    """``sb3-tap evaluate``'s own episode loop counts success as the training-time evaluations do (any step of each
    counted episode), over envs of unequal episodes."""
    from tiny_models import SCRIPTED_LENGTHS, SCRIPTED_SUCCESSES, ZeroAgent, success_vec_env

    from sb3_tap.zoo.evaluate import run_episodes

    returns, lengths, latencies, successes = run_episodes(ZeroAgent(), success_vec_env(True), 5, True, False)
    assert lengths == SCRIPTED_LENGTHS and returns == [float(n) for n in SCRIPTED_LENGTHS] and len(latencies) == 9
    assert successes == SCRIPTED_SUCCESSES
    goal = success_vec_env(True, key="is_success", every_step=False)  # reported only where true
    assert run_episodes(ZeroAgent(), goal, 5, True, False)[3] == SCRIPTED_SUCCESSES
    assert run_episodes(ZeroAgent(), success_vec_env(True, successes=False), 5, True, False)[3] is None


@pytest.fixture
def tap_model_file(tiny_dataset_id: str, tmp_path: Path) -> Path:
    """A tiny TAP model file (its normalisation fitted), evaluated alone: no run directory."""
    from tiny_models import tiny_settings

    from sb3_tap.tap import TAP

    model = TAP("MlpPolicy", tiny_dataset_id, **tiny_settings(TAP))
    model.learn(2, log_interval=0)
    (tmp_path / "tap").mkdir()
    model.save(tmp_path / "tap" / "model.zip")
    return tmp_path / "tap" / "model.zip"


def evaluate_tap(model_file: Path, capsys: pytest.CaptureFixture[str]) -> tuple[dict, str]:
    capsys.readouterr()
    assert main(["evaluate", "--path", str(model_file), "--episodes", "2", "--no-progress", "--overwrite"]) == 0
    report = json.loads((model_file.parent / "evaluation_model_seed0_2ep_1envs.json").read_text())
    return report, capsys.readouterr().out


def test_tap_report_says_whether_planning_adds_anything_over_the_data(
    tap_model_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sb3_tap.zoo.tables import adds_nothing_over_data

    report, out = evaluate_tap(tap_model_file, capsys)
    score = report["normalized_score"]
    flagged = adds_nothing_over_data(score["mean"], score["se"], report["dataset_score"])
    assert report["planning_adds_nothing"] is flagged
    assert ("planning adds nothing over the data here" in out) is flagged
    assert (report["planning_diagnostics"] is not None) is flagged


@pytest.mark.parametrize("dataset_here", [True, False], ids=["dataset", "no-dataset"])
def test_a_flagged_tap_evaluation_prints_and_stores_the_planning_diagnostics(
    tap_model_file: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, dataset_here: bool
) -> None:
    from sb3_tap.zoo import tables

    monkeypatch.setattr(tables, "adds_nothing_over_data", lambda score, se, dataset_score: True)
    if not dataset_here:
        monkeypatch.setenv("MINARI_DATASETS_PATH", str(tap_model_file.parent / "no_datasets"))
    report, out = evaluate_tap(tap_model_file, capsys)
    score = report["normalized_score"]
    assert report["planning_adds_nothing"] is True
    flag = (
        f"planning adds nothing over the data here: score {score['mean']:.1f} +- {score['se']:.1f} vs the dataset's own "
        f"{report['dataset_score']:.1f}"
    )
    assert flag in out
    stored = report["planning_diagnostics"]
    # every visited state, up to GUARD_STATES of them: one per step of the evaluated episodes
    assert stored["n_observations"] == min(256, sum(report["lengths"]))
    assert 0.0 <= stored["ood_binding_rate"] <= 1.0 and stored["first_code_entropy"] > 0
    assert "prior's first code: entropy" in out and "OOD penalty binds on" in out
    assert stored["dataset_compared"] is dataset_here
    if dataset_here:
        assert stored["without_dataset"] is None and stored["first_action_distance"] >= 0
        assert "from the dataset's action at the nearest dataset state" in out
    else:
        assert stored["first_action_distance"] is None and stored["without_dataset"].startswith("dataset not here")
        assert "the comparisons with the data are skipped" in out


def test_the_guard_needs_a_score_and_the_datasets_own() -> None:
    from sb3_tap.zoo.evaluate import check_planning_adds_something, planning_flag_lines

    report: dict = {"normalized_score": None, "dataset_score": 50.0}
    check_planning_adds_something(report, None, None, [], True)
    assert report["planning_adds_nothing"] is None and report["planning_diagnostics"] is None
    report = {"normalized_score": {"mean": 50.5, "se": 1.0}, "dataset_score": 50.0}
    check_planning_adds_something(report, None, None, [], True)  # flagged, but no observations kept
    assert report["planning_adds_nothing"] is True and report["planning_diagnostics"] is None
    assert planning_flag_lines(report)[-1] == "  (no diagnostics: the evaluation kept no observations)"


@pytest.mark.parametrize(("mean", "where"), [(50.5, "(within the s.e.)"), (45.0, "(below it)")], ids=["within", "below"])
def test_the_guard_says_whether_the_score_is_at_the_data_or_below_it(mean: float, where: str) -> None:
    from sb3_tap.zoo.evaluate import check_planning_adds_something, planning_flag_lines

    report: dict = {"normalized_score": {"mean": mean, "se": 1.0}, "dataset_score": 50.0}
    check_planning_adds_something(report, None, None, [], True)
    assert report["planning_adds_nothing"] is True
    assert planning_flag_lines(report)[0].startswith(f"planning adds nothing over the data here: score {mean:.1f} +- 1.0")
    assert where in planning_flag_lines(report)[0]


def test_printed_command_keeps_the_planning_changes_and_the_action_mode(tap_model_file: Path) -> None:
    planning = ["--planning", "beam_width:4", "ood_weight:0"]
    assert main(["evaluate", "--path", str(tap_model_file), "--episodes", "2", "--no-progress", *planning]) == 0
    (report_file,) = tap_model_file.parent.glob("evaluation_*beam_width-4*.json")
    report = json.loads(report_file.read_text())
    command = shlex.split(report["command"])
    assert command[-3:] == planning and "--stochastic" not in command
    assert main([*command[1:], "--no-progress", "--overwrite"]) == 0  # the same file: the same model and settings
    again = json.loads(report_file.read_text())
    assert again["planning"] == report["planning"] == {"beam_width": 4, "ood_weight": 0}
    assert again["returns"] == report["returns"]


def test_the_command_writes_planning_values_as_yaml_reads_them() -> None:
    import yaml

    from sb3_tap.zoo.evaluate import evaluate_command

    planning = {"ood_threshold": "horizon", "prob_threshold": 0.1, "bootstrap": None, "flag": True}
    command = shlex.split(evaluate_command("run", "final", 0, 5, 5, deterministic=False, planning=planning))
    assert "--stochastic" in command
    values = command[command.index("--planning") + 1 :]
    assert {key: yaml.safe_load(value) for key, value in (item.split(":", 1) for item in values)} == planning
