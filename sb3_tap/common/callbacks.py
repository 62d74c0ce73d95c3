"""Callbacks for offline training: evaluation with D4RL normalised scores (and success rates where the env reports
success), resumable checkpoints, and videos of evaluation episodes in tensorboard.

Both count in gradient updates (``model.num_timesteps``) rather than in callback calls, so that a run resumed from a
checkpoint (``learn(..., reset_num_timesteps=False)``) evaluates and saves at the same updates as an uninterrupted one.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import TensorBoardOutputFormat, Video
from stable_baselines3.common.type_aliases import PolicyPredictor
from stable_baselines3.common.vec_env import VecEnv

from sb3_tap.common.active_envs import ActiveEnvsPredictor
from sb3_tap.common.files import atomic_path
from sb3_tap.common.statistics import standard_error
from sb3_tap.common.success import EpisodeSuccesses, success_summary
from sb3_tap.common.video import (
    frames_to_video_tensor,
    gif_summary,
    make_rendering_env,
    record_episode,
    torch_encodes_videos,
)
from sb3_tap.data.scores import normalize_returns, reference_scores


def save_atomically(model: BaseAlgorithm, path: str) -> None:
    """``model.save(path)`` through a temporary file, so that an interruption never leaves a truncated zip at ``path``.

    :param model: model to save
    :param path: destination (``.zip``)
    """
    with atomic_path(path) as temporary, open(temporary, "wb") as file:
        model.save(file)


class EvaluatedEpisodes(NamedTuple):
    """What :func:`evaluate_episodes` gives, one entry per episode in ``evaluate_policy``'s order."""

    #: episode returns
    returns: list[float]
    #: episode lengths
    lengths: list[int]
    #: D4RL normalised scores (None without reference scores)
    scores: list[float] | None
    #: whether each episode succeeded (None when the env reports no ``success`` / ``is_success``; see
    #: :mod:`sb3_tap.common.success`)
    successes: list[bool] | None


def evaluate_episodes(
    model: PolicyPredictor,
    env: gym.Env | VecEnv,
    n_eval_episodes: int,
    deterministic: bool,
    ref_scores: tuple[float, float] | None,
    callback: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
    active_envs_only: bool = True,
    **kwargs: Any,
) -> EvaluatedEpisodes:
    """SB3's ``evaluate_policy``, episode by episode: the returns, the lengths, the D4RL normalised scores (None
    without reference scores) and the successes (None when the env reports none). The evaluation callback, a
    redone final evaluation (``sb3-tap sweep --replan``) and ``sb3-tap evaluate`` all go through it, so a replanned
    or re-evaluated score is computed exactly as the training-time one.

    ``evaluate_policy`` calls ``predict`` on every env at every step until each env has run its share of the
    episodes; here the model only sees the observations of the envs still running theirs
    (:class:`~sb3_tap.common.active_envs.ActiveEnvsPredictor`: a planner does not plan for finished envs). The
    episodes are plain ``evaluate_policy``'s for deterministic actions up to float rounding (an action does not
    depend on the others in its batch, but a CPU's float32 matmuls may round otherwise for a smaller batch, which a
    chaotic env like Hopper can amplify: see :mod:`sb3_tap.common.active_envs`); stochastic actions draw other random
    numbers (the same distribution).

    An episode succeeds when any of its steps reports a true ``success`` or ``is_success`` in its step info, counted
    through ``evaluate_policy``'s callback at the episodes ``evaluate_policy`` itself counts
    (:class:`~sb3_tap.common.success.EpisodeSuccesses`).

    :param model: the agent (anything with SB3's ``predict``: a model, or a wrapper that times its calls)
    :param env: evaluation env or VecEnv
    :param n_eval_episodes: episodes to run
    :param deterministic: deterministic actions
    :param ref_scores: ``(ref_min_score, ref_max_score)`` that normalise the returns, or None
    :param callback: the caller's own ``evaluate_policy`` callback, called after the success count at every step
        (its ``locals_["model"]`` is the :class:`~sb3_tap.common.active_envs.ActiveEnvsPredictor`; the agent is its
        ``model``)
    :param active_envs_only: predict for the running envs only (False: plain ``evaluate_policy``, every env)
    :param kwargs: further ``evaluate_policy`` arguments (``render``, ``warn``)
    """
    successes = EpisodeSuccesses(then=callback)
    predictor: Any = model
    step_callback: Callable[[dict[str, Any], dict[str, Any]], None] = successes
    if active_envs_only:
        n_envs = env.num_envs if isinstance(env, VecEnv) else 1  # evaluate_policy puts a lone env in a DummyVecEnv
        predictor = ActiveEnvsPredictor(model, n_envs, n_eval_episodes, then=successes)
        step_callback = predictor.callback
    returns, lengths = evaluate_policy(
        predictor,
        env,
        n_eval_episodes=n_eval_episodes,
        deterministic=deterministic,
        return_episode_rewards=True,
        callback=step_callback,
        **kwargs,
    )
    assert isinstance(returns, list) and isinstance(lengths, list)
    outcomes = successes.successes
    if outcomes is not None and len(outcomes) != len(returns):  # a miscount would pair outcomes with other episodes
        raise RuntimeError(f"expected one success outcome per episode ({len(returns)}), got {len(outcomes)}")
    scores = normalize_returns(returns, ref_scores).tolist() if ref_scores is not None else None
    return EvaluatedEpisodes([float(r) for r in returns], [int(n) for n in lengths], scores, outcomes)


class NormalizedScoreEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that also reports the D4RL normalised score of the evaluation episodes.

    On top of ``EvalCallback`` it

    - logs ``eval/normalized_score`` (mean over episodes, x100) and ``eval/normalized_score_se`` (standard error),
    - where the env reports ``success`` or ``is_success`` in its step info, logs ``eval/success_rate`` (fraction of
      the episodes that succeeded: any step reporting a true one; see :mod:`sb3_tap.common.success`) and
      ``eval/success_rate_se``; an env that reports neither logs no such key,
    - stores the per-episode scores as ``normalized_scores`` and the per-episode outcomes as ``successes`` (SB3's
      name; only where defined) in ``evaluations.npz`` (next to ``timesteps``, ``results``, ``ep_lengths``),
    - evaluates when ``num_timesteps`` is a multiple of ``eval_freq``, and once more at the end of training if the last
      update was not evaluated (``eval_at_end``),
    - continues an existing ``evaluations.npz`` when training resumes: entries up to the model's current update are
      kept (later ones belong to the interrupted part, which is redone) and the best mean reward is restored from them.

    :param eval_env: evaluation env or VecEnv (one predict call per step for all its envs)
    :param dataset_ids: dataset id(s) whose reference scores normalise the returns (first dataset's)
    :param ref_scores: ``(ref_min_score, ref_max_score)`` instead of ``dataset_ids``; with neither, no score is logged
    :param eval_at_end: evaluate at the end of training when the last update was not already evaluated
    :param resume: continue an existing ``evaluations.npz`` in ``log_path``
    :param kwargs: ``EvalCallback`` arguments (``n_eval_episodes``, ``eval_freq``, ``log_path``,
        ``best_model_save_path``, ``deterministic``, ``verbose``, ...)
    """

    def __init__(
        self,
        eval_env: gym.Env | VecEnv,
        dataset_ids: str | Sequence[str] | None = None,
        ref_scores: tuple[float, float] | None = None,
        eval_at_end: bool = True,
        resume: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(eval_env, **kwargs)
        if ref_scores is None and dataset_ids is not None:
            try:
                ref_scores = reference_scores(dataset_ids)
            except ValueError:
                ref_scores = None  # a dataset without reference scores: returns only
        self.ref_scores = ref_scores
        self.eval_at_end = eval_at_end
        self.resume = resume
        self.evaluations_scores: list[list[float]] = []
        self.last_normalized_score: float | None = None
        self.last_success_rate: float | None = None

    def _init_callback(self) -> None:
        super()._init_callback()
        if self.resume and self.log_path is not None and os.path.isfile(self.log_path + ".npz"):
            self._load_previous(self.log_path + ".npz")

    def _load_previous(self, path: str) -> None:
        with np.load(path) as data:
            keep = np.asarray(data["timesteps"]) <= self.model.num_timesteps
            self.evaluations_timesteps = [int(t) for t in np.asarray(data["timesteps"])[keep]]
            self.evaluations_results = [list(map(float, r)) for r in np.asarray(data["results"])[keep]]
            self.evaluations_length = [list(map(int, n)) for n in np.asarray(data["ep_lengths"])[keep]]
            if "normalized_scores" in data:
                self.evaluations_scores = [list(map(float, s)) for s in np.asarray(data["normalized_scores"])[keep]]
            # files written before success rates, or by an env without them, have no "successes": none are kept
            if "successes" in data and len(data["successes"]) == len(keep):
                self.evaluations_successes = [list(map(bool, s)) for s in np.asarray(data["successes"])[keep]]
            dropped = [float(np.mean(r)) for r in np.asarray(data["results"])[~keep]]
        if self.evaluations_results:
            self.best_mean_reward = max(float(np.mean(r)) for r in self.evaluations_results)
            self.last_mean_reward = float(np.mean(self.evaluations_results[-1]))
        # A best_model.zip saved by a dropped evaluation (one better than every kept one) is not this run's any more
        if dropped and max(dropped) > self.best_mean_reward and self.best_model_save_path is not None:
            best = os.path.join(self.best_model_save_path, "best_model.zip")
            if os.path.isfile(best):
                os.remove(best)

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.num_timesteps % self.eval_freq == 0:
            return self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if self.eval_at_end and (not self.evaluations_timesteps or self.evaluations_timesteps[-1] != self.num_timesteps):
            self.evaluate()

    def evaluate(self) -> bool:
        """Run the evaluation episodes now, record and log them; returns whether training should continue."""
        if self.verbose >= 1:
            print(f"Evaluating {self.n_eval_episodes} episodes at update {self.num_timesteps} ...")
        # Success through evaluate_episodes' own count (any step's success), not SB3's _log_success_callback, which
        # reads is_success at the last step only
        returns, lengths, scores, successes = evaluate_episodes(
            self.model,
            self.eval_env,
            self.n_eval_episodes,
            self.deterministic,
            self.ref_scores,
            render=self.render,
            warn=self.warn,
        )
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(returns)
        self.evaluations_length.append(lengths)
        if scores is not None:
            self.evaluations_scores.append(scores)
        if successes is not None:
            self.evaluations_successes.append(successes)
        if self.log_path is not None:
            self._save_npz()
        self._log(returns, lengths, scores, successes)
        continue_training = True
        mean_reward = float(np.mean(returns))
        self.last_mean_reward = mean_reward
        if mean_reward > self.best_mean_reward:
            self.best_mean_reward = mean_reward
            if self.best_model_save_path is not None:
                save_atomically(self.model, os.path.join(self.best_model_save_path, "best_model.zip"))
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training

    def _save_npz(self) -> None:
        assert self.log_path is not None
        arrays: dict[str, Any] = {
            "timesteps": np.asarray(self.evaluations_timesteps, dtype=np.int64),
            "results": np.asarray(self.evaluations_results, dtype=np.float64),
            "ep_lengths": np.asarray(self.evaluations_length, dtype=np.int64),
        }
        if self.evaluations_scores and len(self.evaluations_scores) == len(self.evaluations_timesteps):
            arrays["normalized_scores"] = np.asarray(self.evaluations_scores, dtype=np.float64)
        if self.evaluations_successes and len(self.evaluations_successes) == len(self.evaluations_timesteps):
            arrays["successes"] = np.asarray(self.evaluations_successes)
        # Through a temporary file: an interruption while writing must not lose the earlier evaluations.
        with atomic_path(self.log_path + ".npz") as temporary:
            np.savez(temporary, **arrays)

    def _log(self, returns: list[float], lengths: list[int], scores: list[float] | None, successes: list[bool] | None) -> None:
        mean_reward, mean_length = float(np.mean(returns)), float(np.mean(lengths))
        self.last_normalized_score = float(np.mean(scores)) if scores is not None else None
        success = success_summary(successes)
        self.last_success_rate = success["success_rate"] if success is not None else None
        if self.verbose >= 1:
            line = f"Eval num_timesteps={self.num_timesteps}, episode_reward={mean_reward:.2f} +/- {np.std(returns):.2f}"
            if scores is not None:
                line += f", normalized_score={np.mean(scores):.1f} +/- {standard_error(scores):.1f} (s.e.)"
            if success is not None:
                line += f", success_rate={success['success_rate']:.2f} +/- {success['success_rate_se']:.2f} (s.e.)"
            print(line)
        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/mean_ep_length", mean_length)
        if scores is not None:
            self.logger.record("eval/normalized_score", float(np.mean(scores)))
            self.logger.record("eval/normalized_score_se", standard_error(scores))
        if success is not None:  # an env without success reports logs no key (not a rate of 0)
            self.logger.record("eval/success_rate", success["success_rate"])
            self.logger.record("eval/success_rate_se", success["success_rate_se"])
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)


CHECKPOINT_PATTERN = re.compile(r"_(\d+)_steps\.zip$")


def list_checkpoints(folder: str, name_prefix: str = "rl_model") -> list[tuple[int, str]]:
    """``(update, path)`` of the checkpoints ``<prefix>_<update>_steps.zip`` in ``folder``, oldest first.

    :param folder: checkpoint folder
    :param name_prefix: file name prefix
    """
    found = []
    for path in glob.glob(os.path.join(glob.escape(folder), f"{name_prefix}_*_steps.zip")):
        match = CHECKPOINT_PATTERN.search(path)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found)


class ResumableCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` saving at multiples of ``save_freq`` updates, atomically, keeping the last few.

    :param save_freq: save when ``num_timesteps`` is a multiple of this
    :param save_path: folder of the checkpoints (``<name_prefix>_<update>_steps.zip``, rl-zoo's names)
    :param name_prefix: file name prefix
    :param keep_last: number of most recent checkpoints kept on disk (0: all)
    :param verbose: 2 prints every save
    """

    def __init__(
        self, save_freq: int, save_path: str, name_prefix: str = "rl_model", keep_last: int = 2, verbose: int = 0
    ) -> None:
        super().__init__(save_freq, save_path, name_prefix=name_prefix, verbose=verbose)
        self.keep_last = keep_last

    def _on_step(self) -> bool:
        if self.save_freq > 0 and self.num_timesteps % self.save_freq == 0:
            path = self._checkpoint_path(extension="zip")
            save_atomically(self.model, path)
            if self.verbose >= 2:
                print(f"Saving model checkpoint to {path}")
            if self.keep_last > 0:
                for _, old in list_checkpoints(self.save_path, self.name_prefix)[: -self.keep_last]:
                    os.remove(old)
        return True


#: The tensorboard tag of :class:`VideoRecorderCallback`'s videos.
VIDEO_TAG = "eval/video"


class VideoRecorderCallback(BaseCallback):
    """Log a video of one evaluation episode to tensorboard (SB3's ``Video``, tag ``eval/video``) every ``video_freq``
    gradient updates and at the end of training.

    The episode runs in an env rendering ``rgb_array`` frames headless (MuJoCo through ``MUJOCO_GL=egl`` unless set):
    by default the model's own evaluation env (``model.make_eval_env(render_mode="rgb_array")``, no dataset needed,
    from the body-tracking camera where the env has one).
    Only the tensorboard output shows videos; the other outputs leave them out. The video goes through SB3's ``Video``
    logger type where torch can encode it (moviepy < 2); with moviepy 2, whose ``moviepy.editor`` torch's
    ``add_video`` needs, the same GIF summary is encoded with imageio and written to SB3's tensorboard writer.

    :param video_freq: record when ``num_timesteps`` is a multiple of this (0: at the end of training only)
    :param make_env: makes the rendering env instead of the model's evaluation env
    :param seed: seed of the episode's reset (the same episode start every time, so videos compare)
    :param deterministic: deterministic actions
    :param fps: frames per second of the video
    :param verbose: 1 prints each recording
    """

    def __init__(
        self,
        video_freq: int,
        make_env: Callable[[], gym.Env] | None = None,
        seed: int = 0,
        deterministic: bool = True,
        fps: int = 30,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if video_freq < 0 or fps < 1:
            raise ValueError(f"expected video_freq >= 0 and fps >= 1, got video_freq={video_freq} and fps={fps}")
        self.video_freq, self.make_env, self.seed = video_freq, make_env, seed
        self.deterministic, self.fps = deterministic, fps
        self.recorded_at: list[int] = []

    def _on_step(self) -> bool:
        if self.video_freq > 0 and self.num_timesteps % self.video_freq == 0:
            self.record()
        return True

    def _on_training_end(self) -> None:
        if not self.recorded_at or self.recorded_at[-1] != self.num_timesteps:
            self.record()

    def record(self) -> None:
        """Run the episode now and log its video at the current update."""
        if self.make_env is not None:
            env = self.make_env()
        else:
            make_eval_env = getattr(self.model, "make_eval_env", None)  # an offline algorithm's; not SB3's own models'
            if make_eval_env is None:
                raise ValueError(
                    f"VideoRecorderCallback needs make_env= for a {type(self.model).__name__} (expected a model with "
                    "make_eval_env, e.g. sb3_tap's algorithms, or an env factory)"
                )
            env = make_rendering_env(make_eval_env)
        try:
            episode = record_episode(self.model, env, seed=self.seed, deterministic=self.deterministic)
        finally:
            env.close()
        if torch_encodes_videos():
            video = Video(frames_to_video_tensor(episode.frames), fps=self.fps)
            self.logger.record(VIDEO_TAG, video, exclude=("stdout", "log", "json", "csv"))
            self.logger.dump(self.num_timesteps)
        else:  # moviepy 2 (no moviepy.editor): the same GIF summary, encoded with imageio, to SB3's tensorboard writer
            for output in self.logger.output_formats:
                if isinstance(output, TensorBoardOutputFormat):
                    output.writer._get_file_writer().add_summary(
                        gif_summary(VIDEO_TAG, episode.frames, self.fps), self.num_timesteps
                    )
                    output.writer.flush()
        self.recorded_at.append(self.num_timesteps)
        if self.verbose >= 1:
            print(f"Recorded a video of {len(episode.rewards)} steps (return {episode.episode_return:.1f}) at update "
                  f"{self.num_timesteps}")  # fmt: skip
