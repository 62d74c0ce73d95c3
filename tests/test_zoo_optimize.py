"""``sb3-tap optimize``: search spaces (and their one-line errors), trials with reported evaluations and pruning, the
study in SQLite (resume after an interruption, two worker processes on one file), the outputs; ``resources:``."""

from __future__ import annotations

import csv
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from sb3_tap.zoo.__main__ import main
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.runs import RunDir
from sb3_tap.zoo.search_space import parse_dimension, parse_search_space

optuna = pytest.importorskip("optuna")

BC_FILE = {
    "default": {
        "n_timesteps": 200,
        "batch_size": 32,
        "learning_rate": 1.0e-3,
        "policy_kwargs": {"net_arch": [16]},
        "eval_freq": 50,
        "eval_episodes": 2,
        "n_envs": 2,
        "checkpoint_freq": 50,
        "log_interval": 100,
    },
    "profiles": {"cheap": {"default": {"n_timesteps": 100}}},
    "search_space": {
        "learning_rate": {"log_uniform": [1.0e-4, 1.0e-2]},
        "batch_size": {"choice": [16, 32]},
        "policy_kwargs.net_arch": {"choice": [[16], [16, 16]]},
    },
}


def write_conf(folder: Path, content: dict[str, Any] | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "bc.yml").write_text(yaml.safe_dump(content or BC_FILE, sort_keys=False))
    return folder


def optimize_args(dataset: str, conf: Path, logs: Path, *extra: str) -> list[str]:
    base = ["optimize", "--algo", "bc", "--dataset", dataset, "--conf-dir", str(conf), "--log-folder", str(logs)]
    return [*base, "--sampler", "random", "--n-startup-trials", "1", *extra]


def out_folder(logs: Path, dataset: str) -> Path:
    return logs / "optimize" / "bc" / dataset.replace("/", "-")


def load(logs: Path, dataset: str) -> Any:
    slug = dataset.replace("/", "-")
    return optuna.load_study(study_name=f"bc-{slug}", storage=f"sqlite:///{out_folder(logs, dataset) / 'study.db'}")


def test_optimize_end_to_end_and_resume(tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    conf, logs = write_conf(tmp_path / "conf"), tmp_path / "logs"
    assert main(optimize_args(tiny_dataset_id, conf, logs, "--n-trials", "3", "--n-evaluations", "4", "--pruner", "none")) == 0
    out = capsys.readouterr().out
    assert "trial 0 is the base configuration: learning_rate = 0.001, batch_size = 32" in out
    study = load(logs, tiny_dataset_id)
    trials = study.get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    assert trials[0].user_attrs["base"] and trials[0].params == {
        "learning_rate": 1e-3,
        "batch_size": 32,
        "policy_kwargs.net_arch": "[16]",
    }
    # every trial is a run directory; its evaluations were reported as they happened (4 per trial)
    for trial in trials:
        run = RunDir(Path(trial.user_attrs["run_dir"]))
        assert run.is_complete()
        assert sorted(trial.intermediate_values) == [50, 100, 150, 200]
        with np.load(run.evaluations_file) as data:
            assert trial.value == pytest.approx(float(np.mean(data["normalized_scores"][-1])))
        assert "# optimize bc-" in (run.path / "command.txt").read_text()

    folder = out_folder(logs, tiny_dataset_id)
    with open(folder / "trials.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [row["number"] for row in rows] == ["0", "1", "2"] and rows[0]["note"] == "base configuration"
    table = (folder / "trials.md").read_text()
    assert "| trial | state | objective | learning_rate | batch_size | policy_kwargs.net_arch |" in table
    assert (folder / "history.png").read_bytes()[:4] == b"\x89PNG"
    best = max(trials, key=lambda t: t.value)
    profile = yaml.safe_load((folder / "best_profile.yml").read_text())["tuned"]
    assert profile["default"]["learning_rate"] == best.params["learning_rate"]
    assert profile["default"]["policy_kwargs"]["net_arch"] == yaml.safe_load(best.params["policy_kwargs.net_arch"])

    # the best profile trains with `train --profile`, from the written conf folder
    run_dir = tmp_path / "tuned_run"
    train = ["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--conf-dir", str(folder / "conf"), "--profile", "tuned"]
    assert main([*train, "--run-dir", str(run_dir), "-n", "20", "--no-progress", "--verbose", "0"]) == 0
    config = RunDir(run_dir).config()
    assert config["learning_rate"] == best.params["learning_rate"] and config["batch_size"] == best.params["batch_size"]

    # the same command with a larger target resumes the study: only the missing trial runs
    capsys.readouterr()
    assert main(optimize_args(tiny_dataset_id, conf, logs, "--n-trials", "4", "--n-evaluations", "4", "--pruner", "none")) == 0
    assert "3 of 4 trials finished" in capsys.readouterr().out
    resumed = load(logs, tiny_dataset_id).get_trials()
    assert len(resumed) == 4 and resumed[3].params["learning_rate"] not in [t.params["learning_rate"] for t in trials]
    # another budget is another search: the stored study refuses it
    assert main(optimize_args(tiny_dataset_id, conf, logs, "--n-trials", "4", "-n", "300")) == 2
    err = capsys.readouterr().err
    assert "was made for another search (its budget differ" in err and "another --study-name" in err


def test_interrupted_trial_resumes_from_its_checkpoint(
    tiny_dataset_id: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sb3_tap.zoo.trials as trials_module

    conf, logs = write_conf(tmp_path / "conf"), tmp_path / "logs"
    args = optimize_args(tiny_dataset_id, conf, logs, "--n-trials", "1", "--n-evaluations", "4", "--pruner", "none")
    original = trials_module.run_trial

    def interrupted(options: Any, report: Any, last: int = 1) -> Any:
        def report_then_stop(update: int, value: float) -> bool:
            if update >= 100:  # Ctrl-C during the second evaluation's report, after the checkpoint at 50
                raise KeyboardInterrupt
            return report(update, value)

        return original(options, report_then_stop, last)

    with monkeypatch.context() as patch:
        patch.setattr(trials_module, "run_trial", interrupted)
        assert main(args) == 130
    study = load(logs, tiny_dataset_id)
    assert [t.state.name for t in study.get_trials()] == ["FAIL", "WAITING"]  # trial 1 will run trial 0 again
    assert main(args) == 0
    first, second = load(logs, tiny_dataset_id).get_trials()
    assert second.state.name == "COMPLETE" and second.user_attrs["resume_of"] == 0 and second.params == first.params
    run = RunDir(Path(second.user_attrs["run_dir"]))
    assert run.path == Path(first.user_attrs["run_dir"]) and run.is_complete()
    assert len((run.path / "command.txt").read_text().splitlines()) == 2  # started, then resumed
    assert sorted(second.intermediate_values) == [50, 100, 150, 200]  # the kept evaluation at 50 reported again
    assert "resumes trial 0" in (out_folder(logs, tiny_dataset_id) / "trials.md").read_text()


def test_pruned_trial_stops_at_its_evaluation(tiny_dataset_id: str, tmp_path: Path) -> None:
    from sb3_tap.zoo.train import TrainOptions
    from sb3_tap.zoo.trials import run_trial

    conf = write_conf(tmp_path / "conf")
    reported: list[tuple[int, float]] = []

    def prune_at_100(update: int, value: float) -> bool:
        reported.append((update, value))
        return update >= 100

    options = TrainOptions(
        algo="bc", datasets=[tiny_dataset_id], seed=0, run_dir=str(tmp_path / "run"), config_dir=str(conf), verbose=0,
        progress_bar=False,
    )  # fmt: skip
    outcome = run_trial(options, prune_at_100)
    assert outcome.pruned and outcome.value is None and outcome.updates == 100
    assert [update for update, _ in reported] == [50, 100]
    assert not RunDir(tmp_path / "run").is_complete()  # a pruned trial leaves no result.json


def test_two_worker_processes_share_one_sqlite_study(tiny_dataset_id: str, tmp_path: Path) -> None:
    conf, logs = (
        write_conf(tmp_path / "conf", {**BC_FILE, "default": {**BC_FILE["default"], "n_timesteps": 600}}),
        tmp_path / "logs",
    )
    args = optimize_args(tiny_dataset_id, conf, logs, "--n-trials", "4", "--n-jobs", "2", "--n-evaluations", "2")
    assert main(args) == 0
    trials = load(logs, tiny_dataset_id).get_trials()
    finished = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert 4 <= len(finished) <= 5  # a worker may start one more trial while the other finishes the last
    assert len({t.user_attrs["run_dir"] for t in trials}) == len(trials)
    assert len({t.user_attrs["worker"] for t in trials}) == 2  # both processes ran trials of the one study
    folder = out_folder(logs, tiny_dataset_id)
    assert sorted(path.name for path in (folder / "logs").iterdir()) == ["worker_0.log", "worker_1.log"]


def one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_search_space_errors(tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    where = "search_space.x of bc.yml"
    cases = {
        "expected {uniform|log_uniform|int|log_int: [low, high]} (optional step: q) or {choice: [values]}, got 0.1": 0.1,
        "unknown distribution 'loguniform' (did you mean 'log_uniform'?); expected one of uniform, log_uniform, int, "
        "log_int, choice": {"loguniform": [1, 2]},
        "log_uniform bounds must be low < high, got [0.002, 0.0001]": {"log_uniform": [2e-3, 1e-4]},
        "log_uniform bounds must be > 0 (a log scale), got [0.0, 1.0]": {"log_uniform": [0.0, 1.0]},
        "int takes [low, high], two integers, got [1.5, 3]": {"int": [1.5, 3]},
        "choice must be a non-empty list of values, got []": {"choice": []},
        "choice values must be distinct, got [1, 1]": {"choice": [1, 1]},
        "expected one distribution of uniform, log_uniform, int, log_int, choice, got ['choice', 'int']": {
            "int": [1, 2],
            "choice": [1],
        },
        "step must be an integer in (0, high - low], got 5": {"int": [1, 3], "step": 5},
    }
    for message, spec in cases.items():
        with pytest.raises(ZooError) as error:
            parse_dimension("x", spec, where)
        assert str(error.value) == f"{where}: {message}"
    with pytest.raises(ZooError, match=re.escape("a and a.b both set a.b")):
        parse_search_space({"a": {"choice": [{"b": 1}]}, "a.b": {"choice": [1]}}, "f.yml")
    assert parse_dimension("n", {"int": [1, 9], "step": 2}, where).contains(5)
    assert not parse_dimension("n", {"int": [1, 9], "step": 2}, where).contains(4)

    # checked against the algorithm when loaded, before any trial: unknown parameter, wrong type, overlaps
    def space(entries: dict[str, Any]) -> list[str]:
        conf = write_conf(tmp_path / "bad", {**BC_FILE, "search_space": entries})
        return optimize_args(tiny_dataset_id, conf, tmp_path / "logs")

    err = one_line_error(capsys, space({"learnin_rate": {"log_uniform": [1e-4, 1e-2]}}))
    assert "search_space.learnin_rate of" in err and "BC does not take 'learnin_rate' (did you mean 'learning_rate'?)" in err
    err = one_line_error(capsys, space({"batch_size": {"uniform": [16, 64]}}))
    assert "search_space.batch_size of" in err and "batch_size must be an integer" in err and "got 16.0" in err
    err = one_line_error(capsys, space({"policy_kwargs.net_arc": {"choice": [[16]]}}))
    assert "does not take policy_kwargs key 'net_arc' (did you mean 'net_arch'?)" in err
    err = one_line_error(capsys, space({"n_timesteps": {"int": [10, 20]}}))
    assert "n_timesteps is a zoo setting, not a hyper-parameter to search" in err
    err = one_line_error(capsys, [*space(BC_FILE["search_space"]), "-params", "batch_size:16"])
    assert "-params sets batch_size, which search_space of" in err and "drop one of them" in err
    conf = write_conf(tmp_path / "none", {key: value for key, value in BC_FILE.items() if key != "search_space"})
    err = one_line_error(capsys, optimize_args(tiny_dataset_id, conf, tmp_path / "logs"))
    assert "has no search_space: section" in err
    err = one_line_error(capsys, [*optimize_args(tiny_dataset_id, tmp_path / "bad", tmp_path / "logs"), "--n-trials", "0"])
    assert err.endswith("--n-trials must be >= 1, got 0")
    # train ignores the search_space: and resources: sections
    run_dir = tmp_path / "run"
    assert main(["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--conf-dir", str(conf), "--run-dir", str(run_dir),
                 "-n", "10", "--no-progress", "--verbose", "0"]) == 0  # fmt: skip


def test_missing_extras_name_the_extra(
    tiny_dataset_id: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import sb3_tap.zoo.extras as extras

    real = extras.importlib.import_module

    def without(name: str) -> Any:
        if name in ("optuna", "ray"):
            raise ImportError(f"No module named {name!r}")
        return real(name)

    monkeypatch.setattr(extras.importlib, "import_module", without)
    err = one_line_error(capsys, optimize_args(tiny_dataset_id, write_conf(tmp_path / "conf"), tmp_path / "logs"))
    assert "sb3-tap optimize needs optuna" in err and 'pip install -e ".[optuna]"' in err
    sweep = tmp_path / "sweep.yml"
    sweep.write_text(yaml.safe_dump({"datasets": [tiny_dataset_id], "algos": {"bc": {}}}))
    err = one_line_error(capsys, ["sweep", str(sweep), "--backend", "ray"])
    assert "the Ray backend (--backend ray) needs ray" in err and 'pip install -e ".[ray]"' in err


def test_resources_sections(tmp_path: Path) -> None:
    from sb3_tap.zoo.resources import run_resources, torch_threads

    content = {
        "default": {"n_timesteps": 10},
        "resources": {"num_cpus": 2, "cuda": {"num_gpus": 0.5}},
        "profiles": {"big": {"resources": {"num_cpus": 4, "memory": 1000}}, "bigger": {"extends": "big", "resources": {}}},
    }
    write_conf(tmp_path, content)
    assert run_resources("bc", None, "cpu", tmp_path) == {"num_cpus": 2, "num_gpus": 0}
    assert run_resources("bc", None, "cuda", tmp_path) == {"num_cpus": 2, "num_gpus": 0.5}
    assert run_resources("bc", "bigger", "auto", tmp_path) == {"num_cpus": 4, "num_gpus": 0, "memory": 1000}
    assert torch_threads({"num_cpus": 0.5}) == 1 and torch_threads({"num_cpus": 4}) == 4
    # the shipped files: a TAP run on CUDA asks for a GPU, on a CPU for none
    assert run_resources("tap", "cpu", "cuda") == {"num_cpus": 1, "num_gpus": 1}
    assert run_resources("bc", "cpu", "cpu") == {"num_cpus": 1, "num_gpus": 0}
    for bad, message in (
        ({"num_gpu": 1}, "unknown key 'num_gpu' in resources of"),
        ({"num_cpus": 0}, "resources of " + str(tmp_path / "bc.yml") + ".num_cpus must be a number > 0, got 0"),
        ({"cuda": {"cuda": {}}}, "unknown key 'cuda' in resources of"),
    ):
        write_conf(tmp_path, {**content, "resources": bad})
        with pytest.raises(ZooError, match=re.escape(message)):
            run_resources("bc", None, "cpu", tmp_path)


@pytest.mark.parametrize("algo", ["bc", "td3bc", "iql", "cql", "tap", "tt"])
def test_shipped_search_spaces_load_and_contain_the_cpu_profile(algo: str) -> None:
    """Every algorithm ships a search space that passes the checks, and the cpu profile's own values lie inside it,
    so a new study's trial 0 is the hand-set configuration it is measured against."""
    from sb3_tap.zoo.config import resolve_hyperparams
    from sb3_tap.zoo.search_space import load_search_space, value_at

    base, _ = resolve_hyperparams(algo, ["sb3tap/hopper/medium-replay-v0"], "cpu")
    dimensions = load_search_space(algo, base)
    assert dimensions
    outside = {d.name: value_at(base, d.name) for d in dimensions if not d.contains(value_at(base, d.name))}
    assert not outside, f"cpu profile values outside {algo}'s search space: {outside}"
