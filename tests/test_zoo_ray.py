"""``sb3-tap sweep --backend ray`` on a local Ray instance (``ray.init(num_cpus=2)``, no network).

A tiny BC sweep end to end: one run's worker is killed after its first checkpoint and the run is retried from it, and
the results equal the local backend's for the same seeds; ``--copy-back`` brings the run directories back; a run that
fails twice is reported and counted in the exit status; refusals (no shared log folder, a run no node holds);
``sb3-tap optimize --backend ray`` with two worker tasks on one SQLite study.
"""

from __future__ import annotations

import glob
import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from sb3_tap.zoo.__main__ import main
from sb3_tap.zoo.runs import RunDir
from sb3_tap.zoo.sweep import load_sweep

ray = pytest.importorskip("ray")

# Long enough (2000 updates, about 2 s) for a kill after the first checkpoint to land mid-way.
BC_PARAMS = {
    "n_timesteps": 2000,
    "eval_freq": 1000,
    "checkpoint_freq": 250,
    "eval_episodes": 2,
    "n_envs": 2,
    "batch_size": 32,
    "policy_kwargs": {"net_arch": [16]},
}


@pytest.fixture(scope="module")
def local_ray() -> Iterator[Any]:
    ray.init(num_cpus=2, num_gpus=0, include_dashboard=False, log_to_driver=False)  # no GPU, even on a GPU machine
    yield ray
    ray.shutdown()


def write_sweep(path: Path, dataset: str, algos: dict[str, Any], log_folder: Path) -> Path:
    content = {"name": "tiny_ray", "log_folder": str(log_folder), "datasets": [dataset], "algos": algos}
    path.write_text(yaml.safe_dump(content, sort_keys=False))
    return path


def kill_after_checkpoint(run_dir: Path, task_name: str, killed: list[int], timeout_s: float = 900.0) -> threading.Thread:
    """A thread that SIGKILLs the Ray worker running ``task_name`` once ``run_dir`` holds a checkpoint.

    The deadline counts from before the sweep starts, so it covers Ray's worker start-up too: on a loaded machine that
    took over two minutes (a 120 s deadline then expired before the first checkpoint and the test failed).
    """

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not killed:
            if glob.glob(str(run_dir / "rl_model_*_steps.zip")):
                for cmdline in glob.glob("/proc/[0-9]*/cmdline"):
                    try:
                        text = Path(cmdline).read_bytes().replace(b"\0", b" ").decode(errors="replace")
                    except OSError:
                        continue
                    if text.startswith(f"ray::{task_name}"):
                        pid = int(cmdline.split("/")[2])
                        os.kill(pid, signal.SIGKILL)
                        killed.append(pid)
                        return
            time.sleep(0.005)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def final_results(run_dir: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    result = json.loads((run_dir / "result.json").read_text())
    with np.load(run_dir / "evaluations.npz") as data:
        arrays = {key: np.asarray(data[key]) for key in data.files}
    return {key: result[key] for key in ("n_timesteps", "final", "best", "seed")}, arrays


def test_ray_sweep_killed_run_resumes_and_matches_local(
    local_ray: Any, tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep_file = write_sweep(
        tmp_path / "sweep.yml", tiny_dataset_id, {"bc": {"seeds": [0, 1], "params": BC_PARAMS}}, tmp_path / "ray_logs"
    )
    sweep = load_sweep(sweep_file)
    victim = sweep.runs[0].run_dir
    killed: list[int] = []
    watcher = kill_after_checkpoint(victim.resolve(), f"sb3tap:bc:{victim.name}", killed)
    assert main(["sweep", str(sweep_file), "--backend", "ray"]) == 0
    watcher.join(timeout=1)
    err = capsys.readouterr().err
    assert killed, "the worker was not killed"
    assert "failed (attempt 1" in err and "WorkerCrashedError" in err and "retrying from its checkpoint at update" in err
    assert all(RunDir(run.run_dir).is_complete() for run in sweep.runs)
    commands = (victim / "command.txt").read_text().splitlines()
    assert len(commands) == 2 and "--backend ray" in commands[0]  # the killed session and the resumed one
    log = (sweep.log_folder / "logs" / f"bc_{victim.name}.log").read_text()
    assert "attempt 2" in log and "resuming from" in log

    # The local backend, same seeds, other log folder: the same evaluations and results.
    assert main(["sweep", str(sweep_file), "--log-folder", str(tmp_path / "local_logs")]) == 0
    local = load_sweep(sweep_file, str(tmp_path / "local_logs"))
    for ray_run, local_run in zip(sweep.runs, local.runs, strict=True):
        ray_result, ray_arrays = final_results(ray_run.run_dir)
        local_result, local_arrays = final_results(local_run.run_dir)
        assert ray_result == local_result
        assert ray_arrays.keys() == local_arrays.keys()
        for key in ray_arrays:
            np.testing.assert_array_equal(ray_arrays[key], local_arrays[key])
    # --report-only and plot read the Ray backend's run directories as the local backend's
    assert main(["sweep", str(sweep_file), "--report-only"]) == 0
    assert "2 of 2 runs finished." in sweep.table_md.read_text()


def test_ray_sweep_copy_back_and_failed_run(
    local_ray: Any, tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = {**BC_PARAMS, "n_timesteps": 20, "env_wrapper": "sb3_tap.wrappers.NoSuchWrapper"}
    algos = {"bc": {"params": {**BC_PARAMS, "n_timesteps": 300}}, "iql": {"params": broken}}
    sweep_file = write_sweep(tmp_path / "sweep.yml", tiny_dataset_id, algos, tmp_path / "logs")
    assert main(["sweep", str(sweep_file), "--backend", "ray", "--copy-back"]) == 1  # one run failed
    err = capsys.readouterr().err
    assert "iql on" in err and "failed (attempt 1" in err and "NoSuchWrapper" in err
    assert "FAILED: iql on" in err and "after 2 attempts" in err and "1 of 2 runs failed" in err
    sweep = load_sweep(sweep_file)
    good = RunDir(sweep.runs[0].run_dir)
    assert good.is_complete() and good.checkpoints() and (good.path / "evaluations.npz").is_file()
    args = yaml.safe_load(good.args_file.read_text())
    assert args["run_dir"] == str(good.path.resolve()) and args["config_dir"] is None  # as the driver would write it
    assert "last training-time evaluation" in (sweep.log_folder / "logs" / f"bc_{good.path.name}.log").read_text()
    assert not list(sweep.log_folder.glob(".sb3tap-ray-marker-*"))


def test_ray_refusals(local_ray: Any, tiny_dataset_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sb3_tap.zoo.ray_cluster import nodes_not_seeing, unfit_requests
    from sb3_tap.zoo.ray_sweep import not_shared_message

    assert nodes_not_seeing(tmp_path / "no-such-marker")  # the one node does not see it
    (tmp_path / "marker").write_text("x")
    assert nodes_not_seeing(tmp_path / "marker") == []
    assert "rerun with --copy-back" in not_shared_message(tmp_path, ["10.0.0.2"])
    assert unfit_requests({"a": {"num_cpus": 1, "num_gpus": 0}}) == []
    assert unfit_requests({"tap run": {"num_cpus": 1, "num_gpus": 1}}) == [
        "tap run asks for CPU 1 (largest node: 2), GPU 1 (largest node: 0)"
    ]
    # a run that cannot fit on any node is refused before anything runs: --device cuda asks for a GPU
    sweep_file = write_sweep(tmp_path / "sweep.yml", tiny_dataset_id, {"bc": {"params": BC_PARAMS}}, tmp_path / "logs")
    assert main(["sweep", str(sweep_file), "--backend", "ray", "--device", "cuda"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no node of the Ray cluster can hold bc on" in err and "GPU 1" in err
    assert not RunDir(load_sweep(sweep_file).runs[0].run_dir).is_run()


def test_optimize_on_ray(local_ray: Any, tiny_dataset_id: str, tmp_path: Path) -> None:
    optuna = pytest.importorskip("optuna")
    conf = tmp_path / "conf"
    conf.mkdir()
    space = {"learning_rate": {"log_uniform": [1.0e-4, 1.0e-2]}, "batch_size": {"choice": [16, 32]}}
    (conf / "bc.yml").write_text(
        yaml.safe_dump({"default": {**BC_PARAMS, "n_timesteps": 100, "eval_freq": 50}, "search_space": space})
    )
    logs = tmp_path / "logs"
    argv = ["optimize", "--algo", "bc", "--dataset", tiny_dataset_id, "--conf-dir", str(conf), "--log-folder", str(logs)]
    assert main([*argv, "--backend", "ray", "--n-jobs", "2", "--n-trials", "3", "--sampler", "random"]) == 0
    folder = logs / "optimize" / "bc" / tiny_dataset_id.replace("/", "-")
    study = optuna.load_study(study_name=f"bc-{folder.name}", storage=f"sqlite:///{folder / 'study.db'}")
    finished = [t for t in study.get_trials() if t.state.name == "COMPLETE"]
    assert len(finished) >= 3 and all(sorted(t.intermediate_values) == [50, 100] for t in finished)
    assert all(RunDir(Path(t.user_attrs["run_dir"])).is_complete() for t in finished)
    assert (folder / "trials.md").is_file() and (folder / "best_profile.yml").is_file()
