"""Tests of ``sb3-tap sweep`` (runs, skip, resume, parallel jobs, results table) and ``sb3-tap plot``."""

from __future__ import annotations

import builtins
import csv
import dataclasses
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from tiny_models import TINY_ZOO_TAP_PARAMS as TINY_TAP_PARAMS

from sb3_tap.zoo.__main__ import main
from sb3_tap.zoo.config import check_hyperparams
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.plots import curves_markdown, find_runs, learning_curves, score_panels
from sb3_tap.zoo.registry import get_algo_class
from sb3_tap.zoo.runs import RunDir
from sb3_tap.zoo.sweep import flatten_params, load_sweep, parse_sweep, resolve_run, warn_changed_runs
from sb3_tap.zoo.tables import ResultRow, adds_nothing_over_data, dataset_labels, markdown_table, read_csv, write_csv

REPO = Path(__file__).parent.parent
SHIPPED_SWEEPS = sorted((REPO / "zoo_configs" / "sweeps").rglob("*.yml"))

TINY_BASELINE_PARAMS = {"n_timesteps": 20, "eval_freq": 10, "checkpoint_freq": 10, "policy_kwargs": {"net_arch": [16]}}


def write_sweep(path: Path, datasets: list[Any], algos: dict[str, Any], **extra: Any) -> Path:
    content = {"name": "tiny", "log_folder": str(path.parent / "sweep_logs"), "datasets": datasets, "algos": algos, **extra}
    path.write_text(yaml.safe_dump(content, sort_keys=False))
    return path


@pytest.fixture
def two_datasets(tiny_dataset_id: str, make_dataset: Callable[..., str]) -> list[Any]:
    return [tiny_dataset_id, [tiny_dataset_id, make_dataset("tiny-expert", seed=2)]]


def test_sweep_table_and_resume(
    two_datasets: list[Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep_file = write_sweep(
        tmp_path / "sweep.yml",
        two_datasets,
        {"bc": {"seeds": [0, 1], "params": TINY_BASELINE_PARAMS}, "tap": {"params": TINY_TAP_PARAMS, "profile": "cpu"}},
        seeds=[0],
        params={"eval_episodes": 2, "n_envs": 2},
    )
    sweep = load_sweep(sweep_file)
    # first seeds dataset by dataset (complete table rows first), further seeds last
    order = [(run.algo, run.seed, sweep.datasets.index(run.dataset)) for run in sweep.runs]
    assert order == [("bc", 0, 0), ("tap", 0, 0), ("bc", 0, 1), ("tap", 0, 1), ("bc", 1, 0), ("bc", 1, 1)]

    # Interrupt the sweep during its fourth run: three finished runs must survive, with their results.
    import sb3_tap.zoo.train as train_module

    original, calls = train_module.train, []

    def interrupted(options: Any) -> Any:
        calls.append(options.run_dir)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return original(options)

    with monkeypatch.context() as patch:
        patch.setattr(train_module, "train", interrupted)
        assert main(["sweep", str(sweep_file)]) == 130
    with open(sweep.results_csv) as handle:
        assert len(list(csv.DictReader(handle))) == 3
    finished = {run.run_dir: RunDir(run.run_dir).result_file.stat().st_mtime_ns for run in sweep.runs[:3]}

    capsys.readouterr()
    assert main(["sweep", str(sweep_file)]) == 0
    out = capsys.readouterr().out
    assert "6 runs, 3 already finished" in out
    for run_dir, mtime in finished.items():
        assert RunDir(run_dir).result_file.stat().st_mtime_ns == mtime  # not redone
    with open(sweep.results_csv) as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 6 and {row["algo"] for row in rows} == {"bc", "tap"}

    table = sweep.table_md.read_text()
    lines = table.splitlines()
    assert lines[2] == "| Dataset | Environment | BC | TAP |"
    assert lines[4].startswith("| Tiny | InvertedPendulum | ") and lines[5].startswith(
        "| Tiny-Tiny-Expert | InvertedPendulum |"
    )
    assert lines[6].startswith("| **Mean** | | ")
    assert " ± " in lines[4].split("|")[3]  # BC: two seeds -> mean ± s.e.
    assert " ± " not in lines[4].split("|")[4]  # TAP: one seed -> mean only
    assert "6 of 6 runs finished." in table
    assert "uccess" not in table and "success_rate" not in sweep.results_csv.read_text()  # no env reports success

    # --report-only rebuilds the table without training; --dry-run lists the runs
    assert main(["sweep", str(sweep_file), "--report-only"]) == 0
    assert "warning" not in capsys.readouterr().err  # nothing changed since the runs trained
    # a finished run is never retrained, but a table that would mix settings says so
    changed = {
        "bc": {"seeds": [0, 1], "params": {**TINY_BASELINE_PARAMS, "batch_size": 8}},
        "tap": {"params": TINY_TAP_PARAMS, "profile": "cpu"},
    }
    write_sweep(sweep_file, two_datasets, changed, seeds=[0], params={"eval_episodes": 2, "n_envs": 2})
    assert main(["sweep", str(sweep_file), "--report-only"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: finished run bc on") == 4 and "other values of batch_size" in err
    assert main(["sweep", str(sweep_file), "--dry-run"]) == 0
    assert capsys.readouterr().out.count("done ") == 6

    # plots of the sweep: learning curves and the bar chart
    capsys.readouterr()
    assert main(["plot", "--sweep", str(sweep_file), "--output", str(tmp_path / "plots")]) == 0
    for name in ("learning_curves.png", "scores.png"):
        data = (tmp_path / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert "| mean of the last 3 |" in (tmp_path / "plots" / "learning_curves.md").read_text()


def fake_run(
    folder: Path, algo: str, seed: int, timesteps: list[int], scores: list[float], successes: list[list[bool]] | None = None
) -> None:
    """A run directory with only what the learning curves read: args.yml and evaluations.npz (2 episodes each, their
    outcomes ``successes`` where given)."""
    path = folder / algo / f"sb3tap-hopper-medium-replay-v0_seed{seed}"
    path.mkdir(parents=True)
    (path / "args.yml").write_text(yaml.safe_dump({"algo": algo, "datasets": ["sb3tap/hopper/medium-replay-v0"]}))
    episodes = np.asarray([[score - 1.0, score + 1.0] for score in scores])
    arrays = {"successes": np.asarray(successes)} if successes is not None else {}
    np.savez(path / "evaluations.npz", timesteps=np.asarray(timesteps), results=episodes, normalized_scores=episodes, **arrays)


def test_learning_curves_markdown(tmp_path: Path) -> None:
    fake_run(tmp_path, "iql", 0, [10, 20, 30, 40], [10.0, 20.0, 30.0, 40.0])
    fake_run(tmp_path, "iql", 1, [10, 20, 30, 40], [20.0, 30.0, 40.0, 50.0])
    fake_run(tmp_path, "bc", 0, [20, 40], [5.0, 7.0])
    text = curves_markdown(learning_curves(find_runs(tmp_path)))
    assert text is not None
    lines = text.splitlines()
    assert "## Hopper Medium-Replay" in lines
    assert "| updates | BC (1 seed) | IQL (2 seeds) |" in lines
    assert "| 10 | — | 15.0 ± 5.0 |" in lines  # BC did not evaluate at 10
    assert "| 40 | 7.0 | 45.0 ± 5.0 |" in lines
    # last 3 evaluations of each seed: IQL (20+30+40)/3 = 30 and (30+40+50)/3 = 40; BC has only 2: (5+7)/2
    assert "| mean of the last 3 | 6.0 | 35.0 ± 5.0 |" in lines
    assert curves_markdown(learning_curves(find_runs(tmp_path / "nothing"))) is None
    with pytest.raises(ValueError, match="last must be a positive number of evaluations, got 0"):
        curves_markdown(learning_curves(find_runs(tmp_path)), last=0)


def test_plot_finished_only(tmp_path: Path) -> None:
    fake_run(tmp_path, "iql", 0, [10, 20], [10.0, 20.0])
    fake_run(tmp_path, "bc", 0, [10, 20], [5.0, 7.0])
    (tmp_path / "iql" / "sb3tap-hopper-medium-replay-v0_seed0" / "result.json").write_text("{}")
    assert [run.path.parent.name for run in find_runs(tmp_path)] == ["bc", "iql"]
    assert [run.path.parent.name for run in find_runs(tmp_path, finished_only=True)] == ["iql"]
    pytest.importorskip("matplotlib")
    assert main(["plot", "--log-folder", str(tmp_path), "--finished-only"]) == 0
    text = (tmp_path / "learning_curves.md").read_text()
    assert "IQL (1 seed)" in text and "BC" not in text  # the unfinished BC run is left out


def test_sweep_parallel_jobs(tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep_file = write_sweep(
        tmp_path / "sweep.yml",
        [tiny_dataset_id],
        {"bc": {"seeds": [0, 1]}},
        params={**TINY_BASELINE_PARAMS, "eval_episodes": 1},
    )
    assert main(["sweep", str(sweep_file), "--jobs", "2"]) == 0
    sweep = load_sweep(sweep_file)
    assert all(RunDir(run.run_dir).is_complete() for run in sweep.runs)
    logs = sorted(path.name for path in (sweep.log_folder / "logs").iterdir())
    assert logs == ["bc_test-invertedpendulum-tiny-v0_seed0.log", "bc_test-invertedpendulum-tiny-v0_seed1.log"]
    with open(sweep.results_csv) as handle:
        assert len(list(csv.DictReader(handle))) == 2


def bad_sweep(capsys: pytest.CaptureFixture[str], path: Path) -> str:
    capsys.readouterr()
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def test_sweep_bad_input(tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sweep.yml"
    write_sweep(path, [tiny_dataset_id], {"bc": {}}, seed=[0])
    assert "unknown key 'seed'" in bad_sweep(capsys, path) and "did you mean 'seeds'" in bad_sweep(capsys, path)
    write_sweep(path, [tiny_dataset_id], {"bcc": {}})
    assert "unknown algorithm 'bcc' (did you mean 'bc'?)" in bad_sweep(capsys, path)
    write_sweep(path, [tiny_dataset_id + "x"], {"bc": {}})
    assert "unknown dataset" in bad_sweep(capsys, path)
    write_sweep(path, [tiny_dataset_id], {"bc": {"params": {"learning_rat": 0.1}}})
    err = bad_sweep(capsys, path)
    assert "sweep run bc on" in err and "'learning_rat' (did you mean 'learning_rate'?)" in err
    write_sweep(path, [tiny_dataset_id], {"bc": {"seeds": "zero"}})
    assert f"seeds of algos.bc of {path} must be an integer" in bad_sweep(capsys, path)
    assert "file not found" in bad_sweep(capsys, tmp_path / "missing.yml")
    write_sweep(path, [tiny_dataset_id, {"ids": [tiny_dataset_id], "label": "Other"}], {"bc": {}, "BC": {}})
    assert "'BC' is 'bc' again" in bad_sweep(capsys, path)
    write_sweep(path, [tiny_dataset_id, [tiny_dataset_id]], {"bc": {}})
    assert "would share the table row" in bad_sweep(capsys, path)
    write_sweep(path, [{"ids": []}], {"bc": {}})
    assert "ids must be a dataset id or a non-empty list of ids, got []" in bad_sweep(capsys, path)
    write_sweep(path, [tiny_dataset_id], [["bc"]])
    assert "expected an algorithm name or {name: {seeds, params, profile}}" in bad_sweep(capsys, path)
    assert not (tmp_path / "sweep_logs").exists()  # nothing ran


def test_plot_needs_matplotlib(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    real_import = builtins.__import__

    def no_matplotlib(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError("No module named 'matplotlib'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    assert main(["plot", "--log-folder", str(tmp_path)]) == 2
    assert "plotting needs matplotlib: pip install" in capsys.readouterr().err
    monkeypatch.undo()
    assert main(["plot", "--log-folder", str(tmp_path)]) == 2
    assert "nothing to plot" in capsys.readouterr().err


def test_labels_and_table_layout() -> None:
    assert dataset_labels(["sb3tap/hopper/medium-v0", "sb3tap/hopper/expert-v0"]) == ("Medium-Expert", "Hopper")
    assert dataset_labels(["sb3tap/halfcheetah/medium-replay-v0"]) == ("Medium-Replay", "HalfCheetah")

    def row(algo: str, dataset: str, seed: int, score: float) -> ResultRow:
        return ResultRow(algo, dataset, "Hopper", "x", seed, 10, score, 1.0, 1.0, 1.0, 10, 1.0, "d")

    rows = [
        row("tap", "Medium", 0, 50.0),
        row("tap", "Medium", 1, 60.0),
        row("bc", "Medium", 0, 40.0),
        row("bc", "Expert", 0, 90),
    ]
    table = markdown_table(rows, [("Medium", "Hopper"), ("Expert", "Hopper")], ["bc", "tap"]).splitlines()
    assert table[0] == "| Dataset | Environment | BC | TAP |"
    assert table[2] == "| Medium | Hopper | 40.0 | **55.0 ± 5.0** |"
    assert table[3] == "| Expert | Hopper | **90.0** | — |"
    assert table[4] == "| **Mean** | | 65.0 | 55.0 (1/2) |"
    assert "finished seeds per dataset: BC 1, TAP 0 to 2." in table[6]  # TAP: 2 seeds on Medium, none on Expert

    # A column with more seeds on some rows marks the cells below its most.
    rows.append(row("bc", "Medium", 1, 60.0))
    table = markdown_table(rows, [("Medium", "Hopper"), ("Expert", "Hopper")], ["bc", "tap"]).splitlines()
    assert table[2] == "| Medium | Hopper | 50.0 ± 10.0 | **55.0 ± 5.0** |"
    assert table[3] == "| Expert | Hopper | **90.0** (1 seed) | — |"


def test_group_means_average_the_rows_of_their_environments() -> None:
    def row(algo: str, dataset: str, environment: str, score: float) -> ResultRow:
        return ResultRow(algo, dataset, environment, "x", 0, 10, score, 1.0, 1.0, 1.0, 10, 1.0, "d")

    rows = [
        row("bc", "Medium", "Hopper", 40.0),
        row("tap", "Medium", "Hopper", 50.0),
        row("bc", "Medium", "Ant", 100.0),
        row("tap", "Medium", "Ant", 20.0),
        row("bc", "Expert", "Hopper", 90.0),
    ]
    datasets = [("Medium", "Hopper"), ("Expert", "Hopper"), ("Medium", "Ant")]
    table = markdown_table(rows, datasets, ["bc", "tap"], group_means={"Hopper only": ["Hopper"]}).splitlines()
    assert table[5] == "| **Mean** | | 76.7 | 35.0 (2/3) |"
    assert table[6] == "| **Mean, Hopper only** | | **65.0** | 50.0 (1/2) |"  # the highest mean of the group is bold


def test_a_mean_row_must_name_environments_of_the_table(tmp_path: Path, tiny_dataset_id: str) -> None:
    environment = load_sweep(write_sweep(tmp_path / "ok.yml", [tiny_dataset_id], {"bc": {}})).datasets[0].environment
    sweep = load_sweep(write_sweep(tmp_path / "ok.yml", [tiny_dataset_id], {"bc": {}}, means={"all": [environment]}))
    assert sweep.means == {"all": [environment]}
    with pytest.raises(
        ZooError, match=rf"means.all of .*: Hoper is not an environment of the table's rows \(expected some of {environment}\)"
    ):
        load_sweep(write_sweep(tmp_path / "bad.yml", [tiny_dataset_id], {"bc": {}}, means={"all": ["Hoper"]}))
    with pytest.raises(ZooError, match="expected a non-empty list of environments, got 'Hopper'"):
        load_sweep(write_sweep(tmp_path / "bad.yml", [tiny_dataset_id], {"bc": {}}, means={"all": "Hopper"}))


def test_dataset_seeds_apply_to_algorithms_without_their_own(tmp_path: Path, tiny_dataset_id: str) -> None:
    expert = {"ids": [tiny_dataset_id], "label": "More", "seeds": [0, 1, 2]}
    sweep_file = write_sweep(tmp_path / "sweep.yml", [tiny_dataset_id, expert], {"bc": {}, "tap": {"seeds": [5]}}, seeds=[0])
    sweep = load_sweep(sweep_file)
    seeds = {(run.algo, run.dataset.label): [] for run in sweep.runs}
    for run in sweep.runs:
        seeds[(run.algo, run.dataset.label)].append(run.seed)
    # bc: the file's seeds on the first row, the row's own on the second; tap's own seeds win on both rows
    assert seeds == {("bc", "Tiny"): [0], ("bc", "More"): [0, 1, 2], ("tap", "Tiny"): [5], ("tap", "More"): [5]}
    # first seeds first: every row's seed-0 runs before the second row's extra seeds
    assert [(run.algo, run.seed) for run in sweep.runs][-2:] == [("bc", 1), ("bc", 2)]


def test_bad_dataset_seeds_are_refused(tmp_path: Path, tiny_dataset_id: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_sweep(tmp_path / "sweep.yml", [{"ids": [tiny_dataset_id], "seeds": ["a"]}], {"bc": {}})
    assert f"seeds of datasets of {path} ({tiny_dataset_id}) must be an integer or a list of integers" in bad_sweep(
        capsys, path
    )


def test_a_sweep_built_in_code_parses_as_its_file_does(tiny_dataset_id: str, tmp_path: Path) -> None:
    path = write_sweep(tmp_path / "sweep.yml", [tiny_dataset_id], {"bc": {}, "iql": {"seeds": [3]}}, seeds=[0, 1])
    from_file, from_mapping = load_sweep(path), parse_sweep(yaml.safe_load(path.read_text()), str(path))
    assert [(run.algo, run.seed, run.run_dir) for run in from_file.runs] == [
        (run.algo, run.seed, run.run_dir) for run in from_mapping.runs
    ]
    assert [run.seed for run in from_mapping.runs] == [0, 3, 1]
    assert parse_sweep({"datasets": [tiny_dataset_id], "algos": ["bc"]}, "built", default_name="mine").name == "mine"
    with pytest.raises(ZooError, match="built has no algos"):
        parse_sweep({"datasets": [tiny_dataset_id]}, "built")
    with pytest.raises(ZooError, match="built must be a mapping"):
        parse_sweep([tiny_dataset_id], "built")


def test_flatten_params_round_trip() -> None:
    from sb3_tap.zoo.config import parse_params

    params = {"batch_size": 32, "planner": "beam", "termination_penalty": None, "policy_kwargs": {"net_arch": [16, 16]}}
    assert parse_params(flatten_params(params)) == params
    # a mapping keyed by class paths is one value, not nested keys
    wrapper = {"env_wrapper": {"sb3_tap.wrappers.NormalizedScoreWrapper": {"ref_min_score": 0.0, "ref_max_score": 1.0}}}
    assert parse_params(flatten_params(wrapper)) == wrapper


def test_sweep_and_algo_params_merge_key_by_key(tiny_dataset_id: str, tmp_path: Path) -> None:
    path = write_sweep(
        tmp_path / "sweep.yml",
        [tiny_dataset_id],
        [{"bc": {"params": {"policy_kwargs": {"net_arch": [8]}}}}, "iql"],  # algos as a list of names and mappings
        params={"n_timesteps": 5, "policy_kwargs": {"activation_fn": "tanh"}},
    )
    runs = {run.algo: run for run in load_sweep(path).runs}
    assert runs["bc"].params == {"n_timesteps": 5, "policy_kwargs": {"activation_fn": "tanh", "net_arch": [8]}}
    assert runs["iql"].params == {"n_timesteps": 5, "policy_kwargs": {"activation_fn": "tanh"}}


@pytest.mark.parametrize("path", SHIPPED_SWEEPS, ids=lambda path: str(path.relative_to(REPO / "zoo_configs")))
def test_shipped_sweeps_load_and_their_finished_runs_match_the_files(
    path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every sweep file parses, every run's hyper-parameters pass the algorithm's checks, and every committed finished
    run was trained with what the files now give it (so a table never mixes settings silently). A file whose documented
    command passes ``--conf-dir`` (a tuned profile) is checked with that folder."""
    monkeypatch.chdir(REPO)  # log folders are relative to the repository root
    conf_dir = re.search(r"--conf-dir\s+(\S+)", path.read_text())
    config_dir = conf_dir.group(1) if conf_dir else None
    sweep = load_sweep(path)
    assert sweep.runs
    for run in sweep.runs:
        hyperparams, sources = resolve_run(run, config_dir)
        check_hyperparams(get_algo_class(run.algo), hyperparams, sources)
    assert warn_changed_runs(sweep, config_dir) == []


def result_row(algo: str, dataset: str, environment: str, seed: int, score: float, success: float | None = None) -> ResultRow:
    se = None if success is None else 0.1
    return ResultRow(algo, dataset, environment, "x", seed, 10, score, 1.0, 1.0, 1.0, 10, 1.0, "d", success, se)


def test_success_table_and_columns_only_when_some_run_has_a_success_rate(tmp_path: Path) -> None:
    locomotion = [result_row("bc", "Medium", "Hopper", 0, 40.0), result_row("tap", "Medium", "Hopper", 0, 50.0)]
    assert "uccess" not in markdown_table(locomotion, title="t")
    write_csv(locomotion, tmp_path / "locomotion.csv")
    assert "success" not in (tmp_path / "locomotion.csv").read_text()
    assert read_csv(tmp_path / "locomotion.csv") == locomotion  # a file without the columns: rows without rates

    pen = [
        result_row("bc", "Expert", "Pen", 0, 90.0, 0.5),
        result_row("bc", "Expert", "Pen", 1, 100.0, 0.7),
        result_row("tap", "Expert", "Pen", 0, 80.0, 0.2),
    ]
    rows = locomotion + pen
    groups = {"Pen": ["Pen"], "Hopper": ["Hopper"]}
    lines = markdown_table(rows, title="t", group_means=groups).splitlines()
    at = lines.index("## t: success rate (%)")
    # the score table is the one without success rates, word for word
    without = [dataclasses.replace(row, success_rate=None, success_rate_se=None) for row in rows]
    assert "\n".join(lines[: at - 1]) + "\n" == markdown_table(without, title="t", group_means=groups)
    # percent, mean ± s.e. over seeds of each seed's rate; only the datasets (and mean rows) of envs reporting success
    assert lines[at + 2 :] == [
        "| Dataset | Environment | BC | TAP |",
        "|---|---|---|---|",
        "| Expert | Pen | **60.0 ± 10.0** | 20.0 |",
        "| **Mean** | | 60.0 | 20.0 |",
        "| **Mean, Pen** | | **60.0** | 20.0 |",
        "",
        "Success rate (%) of the final evaluation: the share of its episodes of which any step reported a true "
        "`success` or `is_success`; mean ± standard error over seeds of each seed's rate (mean only for one seed); "
        "seeds per dataset: BC 2, TAP 1.",
    ]

    write_csv(rows, tmp_path / "results.csv")
    header = (tmp_path / "results.csv").read_text().splitlines()[0]
    assert header.endswith(",run_dir,success_rate,success_rate_se")
    assert read_csv(tmp_path / "results.csv") == rows
    assert [label for label, _ in score_panels(tmp_path / "results.csv")] == ["normalised score", "success rate (%)"]
    assert [label for label, _ in score_panels(tmp_path / "locomotion.csv")] == ["normalised score"]

    # result.json files: with the keys, and without (an env without success reports, or an older run)
    result = {"algo": "bc", "datasets": ["sb3tap/pen/expert-v0"], "seed": 0, "n_timesteps": 10}
    final = {"episodes": 10, "normalized_score": 90.0, "success_rate": 0.3, "success_rate_se": 0.15}
    row = ResultRow.from_result({**result, "final": final}, "d")
    assert (row.environment, row.success_rate, row.success_rate_se) == ("Pen", 0.3, 0.15)
    del final["success_rate"], final["success_rate_se"]
    row = ResultRow.from_result({**result, "final": final}, "d")
    assert row.success_rate is None and row.success_rate_se is None and row.normalized_score == 90.0


def test_success_curves_from_evaluations(tmp_path: Path) -> None:
    fake_run(tmp_path, "iql", 0, [10, 20], [10.0, 20.0], successes=[[True, False], [True, True]])
    fake_run(tmp_path, "iql", 1, [10, 20], [10.0, 20.0], successes=[[False, False], [True, False]])
    fake_run(tmp_path / "old", "bc", 0, [10, 20], [5.0, 7.0])  # no successes in its evaluations.npz
    curves = learning_curves(find_runs(tmp_path), "successes")
    assert list(curves) == ["Hopper Medium-Replay"] and list(curves["Hopper Medium-Replay"]) == ["iql"]
    text = curves_markdown(curves, key="successes")
    assert text is not None
    lines = text.splitlines()
    assert lines[0] == "# Success curves" and "`success` or `is_success`" in lines[2]
    assert "| 10 | 25.0 ± 25.0 |" in lines and "| 20 | 75.0 ± 25.0 |" in lines  # percent, over the two seeds
    assert learning_curves(find_runs(tmp_path / "old"), "successes") == {}
    assert "BC (1 seed)" in (curves_markdown(learning_curves(find_runs(tmp_path))) or "")  # the score curves: all runs
    with pytest.raises(ValueError, match="expected key to be one of normalized_scores, successes, got 'scores'"):
        learning_curves(find_runs(tmp_path), "scores")

    pytest.importorskip("matplotlib")
    assert main(["plot", "--log-folder", str(tmp_path / "old")]) == 0
    assert not list((tmp_path / "old").glob("success_curves.*"))  # no env reports success: no success figure
    assert main(["plot", "--log-folder", str(tmp_path)]) == 0
    assert (tmp_path / "success_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "success_curves.md").read_text() == text


@pytest.mark.parametrize(
    ("score", "se", "dataset_score", "flagged"),
    [
        (51.6, 1.5, 52.7, True),  # the run: within its s.e.
        (52.7, 0.0, 52.7, True),  # one episode: the very score
        (80.0, 3.0, 52.7, False),
        (49.6, 3.0, 52.7, True),  # 3.1 below: worse than the data, flagged too
        (55.0, 3.0, 52.7, True),  # 2.3 above: within the s.e.
        (55.8, 3.0, 52.7, False),  # 3.1 above: just outside
        (None, 1.0, 52.7, False),
        (51.6, None, 52.7, False),
        (51.6, 1.5, None, False),
        (float("nan"), 1.5, 52.7, False),
    ],
)
def test_adds_nothing_over_data(score: float | None, se: float | None, dataset_score: float | None, flagged: bool) -> None:
    assert adds_nothing_over_data(score, se, dataset_score) is flagged


def test_tap_cells_not_above_the_datasets_score_by_their_se_are_marked(tmp_path: Path) -> None:
    from sb3_tap.zoo.tables import NEAR_DATA_MARKER

    def row(algo: str, dataset: str, seed: int, score: float, se: float, dataset_score: float | None) -> ResultRow:
        return ResultRow(
            algo, dataset, "Hopper", "x", seed, 10, score, se, 1.0, 1.0, 10, 1.0, "d", dataset_score=dataset_score
        )

    rows = [
        row("tap", "Medium", 0, 50.0, 9.0, 52.7),  # two seeds: mean 52.0, s.e. over seeds 2.0 (not the episodes' 9.0)
        row("tap", "Medium", 1, 54.0, 9.0, 52.7),
        row("tap", "Expert", 0, 80.0, 1.0, 110.0),  # far below the data: worse than it, marked too
        row("tap", "Replay", 0, 30.0, 2.0, 31.0),  # one seed: within the run's s.e. over episodes
        row("tap", "Random", 0, 5.0, 2.0, None),  # an older run's result.json: no dataset score, no mark
        row("bc", "Medium", 0, 52.0, 1.0, 52.7),  # not a planner: never marked
    ]
    datasets = [("Medium", "Hopper"), ("Expert", "Hopper"), ("Replay", "Hopper"), ("Random", "Hopper")]
    lines = markdown_table(rows, datasets, ["bc", "tap"]).splitlines()
    assert lines[2] == f"| Medium | Hopper | **52.0** | **52.0 ± 2.0** {NEAR_DATA_MARKER} |"  # a tie: both bold
    assert lines[3] == f"| Expert | Hopper | — | **80.0** (1 seed) {NEAR_DATA_MARKER} |"
    assert lines[4] == f"| Replay | Hopper | — | **30.0** (1 seed) {NEAR_DATA_MARKER} |"
    assert lines[5] == "| Random | Hopper | — | **5.0** (1 seed) |"
    (footnote,) = [line for line in lines if line.startswith(f"{NEAR_DATA_MARKER}: ")]
    assert "by more than its standard error" in footnote and "planning adds nothing over the data there" in footnote
    # further from the data: 50 and 60 (mean 55.0, s.e. 5.0) is within 2.3 of 52.7, so take 58 and 60 (59.0 +- 1.0)
    rows[0], rows[1] = row("tap", "Medium", 0, 58.0, 9.0, 52.7), row("tap", "Medium", 1, 60.0, 9.0, 52.7)
    rows[2] = row("tap", "Expert", 0, 112.0, 1.0, 110.0)  # 2 above, s.e. 1
    rows[3] = row("tap", "Replay", 0, 31.6, 0.5, 31.0)  # 0.6 above, s.e. 0.5
    table = markdown_table(rows, datasets, ["bc", "tap"])
    assert NEAR_DATA_MARKER not in table

    # results.csv keeps the dataset's score (a column only when some run has one)
    write_csv(rows, tmp_path / "results.csv")
    assert (tmp_path / "results.csv").read_text().splitlines()[0].endswith(",run_dir,dataset_score")
    assert read_csv(tmp_path / "results.csv") == rows
    old = [dataclasses.replace(r, dataset_score=None) for r in rows]
    write_csv(old, tmp_path / "old.csv")
    assert "dataset_score" not in (tmp_path / "old.csv").read_text() and read_csv(tmp_path / "old.csv") == old

    # result.json: with the key, and without (a run from before it was kept)
    result = {"algo": "tap", "datasets": ["sb3tap/hopper/medium-v0"], "seed": 0, "n_timesteps": 10}
    final = {"episodes": 10, "normalized_score": 52.0, "normalized_score_se": 1.0}
    assert ResultRow.from_result({**result, "final": final, "dataset_score": 52.7}, "d").dataset_score == 52.7
    assert ResultRow.from_result({**result, "final": final}, "d").dataset_score is None


def test_cells_tuned_on_their_own_dataset_are_marked_with_the_evidence(tmp_path: Path) -> None:
    from sb3_tap.zoo.tables import TUNED_MARKER

    def row(algo: str, dataset: str, seed: int, score: float, tuned: str | None) -> ResultRow:
        return ResultRow(algo, dataset, "Hopper", "x", seed, 10, score, 1.0, 1.0, 1.0, 10, 1.0, "d", tuned=tuned)

    rows = [
        row("tap", "Replay", 0, 50.0, "the OOD rule, by an A/B here"),
        row("tap", "Replay", 1, 54.0, "the OOD rule, by an A/B here"),
        row("tap", "Medium", 0, 40.0, None),
        row("iql", "Replay", 0, 45.0, None),
    ]
    lines = markdown_table(rows, [("Replay", "Hopper"), ("Medium", "Hopper")], ["tap", "iql"]).splitlines()
    assert lines[2] == f"| Replay | Hopper | **52.0 ± 2.0** {TUNED_MARKER} | 45.0 |"
    assert lines[3] == "| Medium | Hopper | **40.0** (1 seed) | — |"
    (footnote,) = [line for line in lines if line.startswith(f"{TUNED_MARKER}: ")]
    assert "TAP on Hopper Replay: the OOD rule, by an A/B here" in footnote and "Medium" not in footnote
    untuned = [dataclasses.replace(r, tuned=None) for r in rows]
    assert TUNED_MARKER not in markdown_table(untuned)
    # results.csv keeps it (a column only when some run has one)
    write_csv(rows, tmp_path / "results.csv")
    assert (tmp_path / "results.csv").read_text().splitlines()[0].endswith(",run_dir,tuned")
    assert read_csv(tmp_path / "results.csv") == rows
    write_csv(untuned, tmp_path / "old.csv")
    assert "tuned" not in (tmp_path / "old.csv").read_text() and read_csv(tmp_path / "old.csv") == untuned
