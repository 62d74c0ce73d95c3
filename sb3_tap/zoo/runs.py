"""Run directories of the zoo: naming, the files a run writes, and whether it is complete or resumable.

A run lives in ``<log_folder>/<algo>/<dataset-slug>_<N>/`` (N: the next free index, as in rl-baselines3-zoo)::

    <slug>.zip              final model (rl-zoo's name for it)
    best_model.zip          best evaluation so far (EvalCallback)
    rl_model_<k>_steps.zip  latest checkpoints (resume from the newest)
    evaluations.npz         timesteps, results, ep_lengths, normalized_scores of every evaluation
    config.yml              resolved hyper-parameters
    args.yml                command-line arguments (and the algorithm, datasets, seed actually used)
    command.txt             the command line(s) that ran in this directory
    result.json             summary of the final evaluation, written last: its presence marks a complete run
    evaluation_*.json       written by ``sb3-tap evaluate``, one per model / seeds / episodes / envs / planning
    tensorboard/            tensorboard events (unless ``-tb DIR`` put them elsewhere)
"""

from __future__ import annotations

import glob
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_tap.common.callbacks import list_checkpoints
from sb3_tap.zoo.config import load_yaml
from sb3_tap.zoo.errors import ZooError

CHECKPOINT_PREFIX = "rl_model"


def dataset_slug(dataset_ids: Sequence[str]) -> str:
    """A file-name friendly name of one or several dataset ids.

    ``sb3tap/hopper/medium-v0`` -> ``sb3tap-hopper-medium-v0``; ids sharing ``namespace/env/`` are joined by their last
    part: ``[sb3tap/hopper/medium-v0, sb3tap/hopper/expert-v0]`` -> ``sb3tap-hopper-medium-v0+expert-v0``.

    :param dataset_ids: Minari dataset ids
    """
    first = dataset_ids[0]
    prefix = first.rsplit("/", 1)[0] + "/" if "/" in first else ""
    if prefix and all(other.startswith(prefix) for other in dataset_ids[1:]):
        name = first + "".join("+" + other[len(prefix) :] for other in dataset_ids[1:])
    else:
        name = "+".join(dataset_ids)
    return re.sub(r"[^A-Za-z0-9_.+-]", "-", name)


def next_run_dir(log_folder: str | Path, algo: str, slug: str) -> Path:
    """``<log_folder>/<algo>/<slug>_<N>`` with N one more than the largest existing index (rl-zoo's numbering).

    :param log_folder: root log folder
    :param algo: registry name of the algorithm
    :param slug: dataset slug
    """
    folder = Path(log_folder) / algo
    largest = 0
    for path in glob.glob(os.path.join(glob.escape(str(folder)), glob.escape(slug) + "_[0-9]*")):
        suffix = path.rsplit("_", 1)[-1]
        if suffix.isdigit() and path[: -len(suffix) - 1] == os.path.join(str(folder), slug):
            largest = max(largest, int(suffix))
    return folder / f"{slug}_{largest + 1}"


@dataclass
class RunDir:
    """The files of one run directory.

    :param path: the run directory
    """

    path: Path

    def __post_init__(self) -> None:
        self.path = Path(self.path)

    @property
    def args_file(self) -> Path:
        return self.path / "args.yml"

    @property
    def config_file(self) -> Path:
        return self.path / "config.yml"

    @property
    def result_file(self) -> Path:
        return self.path / "result.json"

    @property
    def evaluations_file(self) -> Path:
        return self.path / "evaluations.npz"

    @property
    def best_model(self) -> Path:
        return self.path / "best_model.zip"

    def is_run(self) -> bool:
        """Whether the directory holds a run (its ``args.yml``)."""
        return self.args_file.is_file()

    def require_run(self) -> RunDir:
        """Self, or a ZooError saying why this is not a run directory."""
        if not self.path.is_dir():
            raise ZooError(f"run directory not found: {self.path}")
        if not self.is_run():
            raise ZooError(f"{self.path} is not a run directory (no args.yml; expected <log-folder>/<algo>/<dataset>_<N>)")
        return self

    def args(self) -> dict[str, Any]:
        """The saved ``args.yml``."""
        data = load_yaml(self.require_run().args_file)
        if not isinstance(data, dict) or "algo" not in data or "datasets" not in data:
            raise ZooError(f"{self.args_file} is not a zoo args.yml (no algo / datasets)")
        return data

    def config(self) -> dict[str, Any]:
        """The saved resolved hyper-parameters (``config.yml``)."""
        if not self.config_file.is_file():
            raise ZooError(f"{self.path} has no config.yml")
        data = load_yaml(self.config_file)
        if not isinstance(data, dict):
            raise ZooError(f"{self.config_file} is not a mapping")
        return data

    def final_model(self, slug: str | None = None) -> Path:
        """Path of the final model (``<slug>.zip``).

        :param slug: dataset slug (default: from ``args.yml``)
        """
        if slug is None:
            slug = dataset_slug(self.args()["datasets"])
        return self.path / f"{slug}.zip"

    def checkpoints(self) -> list[tuple[int, str]]:
        """``(update, path)`` of the checkpoints, oldest first."""
        return list_checkpoints(str(self.path), CHECKPOINT_PREFIX)

    def is_complete(self) -> bool:
        """Whether the run finished (its ``result.json``, written whole after the final model, can be read)."""
        return self.result() is not None

    def result(self) -> dict[str, Any] | None:
        """The ``result.json`` of a complete run, else None (also for a file that does not parse: the run is redone)."""
        if not self.result_file.is_file():
            return None
        try:
            with open(self.result_file) as handle:
                data = json.load(handle)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None
        return data if isinstance(data, dict) else None
