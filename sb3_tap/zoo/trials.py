"""One trial of ``sb3-tap optimize``: a zoo training run whose evaluations are reported as they happen.

A trial is an ordinary run directory (``train``'s files, resumable from its checkpoints, ``result.json`` when it
finishes), trained like :func:`sb3_tap.zoo.train.train` with one more SB3 callback: :class:`ReportEvaluations`, a child
of the evaluation callback that hands every evaluation's score to a ``report(step, value) -> prune`` function (Optuna's
``trial.report`` and ``trial.should_prune``) and stops training when it says so. A pruned trial keeps its directory
without ``result.json``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_tap.zoo.errors import ZooError

#: ``report(update, value)`` -> whether to stop the trial (pruned)
Reporter = Callable[[int, float], bool]


def evaluation_values(scores: Sequence[Sequence[float]], returns: Sequence[Sequence[float]]) -> list[float]:
    """The value of each evaluation: the mean normalised score over its episodes (the mean return without scores).

    :param scores: per evaluation, the episodes' normalised scores (empty without reference scores)
    :param returns: per evaluation, the episodes' returns
    """
    if scores and len(scores) == len(returns):
        return [float(np.mean(episodes)) for episodes in scores]
    return [float(np.mean(episodes)) for episodes in returns]


def objective_value(values: Sequence[float], last: int = 1) -> float:
    """The objective of a finished trial: the mean of its last ``last`` evaluation values.

    :param values: evaluation values in order
    :param last: how many of the last evaluations to average (1: the final evaluation)
    :raises ZooError: when there is no evaluation
    """
    if not values:
        raise ZooError("the trial has no evaluation to score (eval_episodes must be > 0)")
    return float(np.mean(values[-last:]))


class ReportEvaluations(BaseCallback):
    """Child of a :class:`~sb3_tap.common.callbacks.NormalizedScoreEvalCallback`: reports each evaluation, may prune.

    Evaluations that a resumed run loaded from its ``evaluations.npz`` are reported first (a retried trial starts
    with the history of the run it continues).

    :param report: ``report(update, value)`` returns True to stop training (the trial is pruned)
    """

    def __init__(self, report: Reporter) -> None:
        super().__init__(verbose=0)
        self.report = report
        self.pruned = False
        self.reported = 0

    def _report_new(self) -> bool:
        parent: Any = self.parent  # the NormalizedScoreEvalCallback
        assert parent is not None
        values = evaluation_values(parent.evaluations_scores, parent.evaluations_results)
        for index in range(self.reported, len(values)):
            self.reported = index + 1
            if self.report(int(parent.evaluations_timesteps[index]), values[index]):
                self.pruned = True
        return not self.pruned

    def _init_callback(self) -> None:
        self._report_new()

    def _on_step(self) -> bool:
        return self._report_new()


@dataclass
class TrialOutcome:
    """What a trial run ended with.

    :param pruned: stopped by the pruner (no ``result.json``)
    :param value: the objective (None when pruned)
    :param values: every evaluation value
    :param updates: gradient updates reached
    :param wall_s: training wall time of this session
    """

    pruned: bool
    value: float | None
    values: list[float]
    updates: int
    wall_s: float


def _saved_values(run: Any) -> list[float]:
    with np.load(run.evaluations_file) as data:
        scores = np.asarray(data["normalized_scores"]).tolist() if "normalized_scores" in data else []
        return evaluation_values(scores, np.asarray(data["results"]).tolist())


def run_trial(options: Any, report: Reporter, last: int = 1) -> TrialOutcome:
    """Train (or resume, or read when complete) one trial's run directory with evaluations reported to ``report``.

    :param options: the run's :class:`~sb3_tap.zoo.train.TrainOptions`
    :param report: receives ``(update, value)`` after every evaluation, returns True to prune
    :param last: objective = mean of the last ``last`` evaluation values
    :raises ZooError: for bad input, no evaluation, or a diverged run
    """
    import torch

    from sb3_tap.common.callbacks import save_atomically
    from sb3_tap.common.files import write_json_atomically
    from sb3_tap.zoo.runs import dataset_slug
    from sb3_tap.zoo.train import _build_model, _callbacks, _result, _write_run_files, learn_remaining, plan_run

    if options.threads > 0:
        torch.set_num_threads(options.threads)
    plan = plan_run(options)
    run = plan.run
    if plan.complete:  # finished before the trial was told (an interruption in between): its result stands
        values, result = _saved_values(run), run.result() or {}
        return TrialOutcome(False, objective_value(values, last), values, int(result.get("n_timesteps", 0)), 0.0)
    tensorboard_log = str(run.path / "tensorboard")
    resuming = plan.checkpoint is not None
    model = _build_model(plan, options, tensorboard_log)
    callbacks, evaluation = _callbacks(plan, model, options)
    if evaluation is None:
        raise ZooError("optimize needs evaluations: eval_episodes must be > 0")
    reporter = ReportEvaluations(report)
    evaluation.callback, reporter.parent = reporter, evaluation
    _write_run_files(plan, options)
    wall, session_updates = learn_remaining(plan, model, callbacks, options, resuming)
    values = evaluation_values(evaluation.evaluations_scores, evaluation.evaluations_results)
    if reporter.pruned:
        return TrialOutcome(True, None, values, int(model.num_timesteps), wall)
    save_atomically(model, str(run.final_model(dataset_slug(plan.datasets))))
    write_json_atomically(run.result_file, _result(plan, model, evaluation, wall, session_updates))
    return TrialOutcome(False, objective_value(values, last), values, int(model.num_timesteps), wall)
