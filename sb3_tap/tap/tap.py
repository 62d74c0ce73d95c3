"""The Trajectory Autoencoding Planner (Jiang et al., "Efficient Planning in a Compact Latent Action Space").

Training has the paper's two stages, counted in gradient updates by ``learn``:
1. the state-conditional VQ-VAE on trajectory windows (masked MSE on s, a, r, V with action weight 5, BCE on the
   past-end flag, commitment loss), until update ``prior_start``;
2. the prior on the codes the frozen encoder gives every window (cross-entropy over K).

With ``value_critic=True`` an expectile value critic (IQL's V and twin Q, :mod:`sb3_tap.common.expectile`) also trains on
the dataset's transitions through both stages (``critic_updates`` per update, its own networks and optimizers, the
rewards the windows hold); the planner uses it under ``bootstrap="critic"``, ``planner="critic"`` and
``first_action_advantage`` (:class:`~sb3_tap.tap.planning.PlannerConfig`), and ``prior_advantage_temperature > 0``
weighs each window in the prior's loss by the critic's advantage of its segment (advantage-weighted regression over
code sequences; the paper's prior is the plain maximum likelihood). :meth:`TAP.reset_prior` retrains the prior stage
alone on a trained model's VQ-VAE.

``predict`` plans in the latent space (beam search by default) and executes the first action of the best plan
(or the next ``replan_every`` actions of it, carried between calls in SB3's ``state``: see :meth:`TAPPolicy.predict`).
The planning settings are one object, the policy's (``model.planning``, changed by ``set_planning``).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import polyak_update, update_learning_rate

from sb3_tap.common.expectile import advantage_weights, expectile_loss, td_target, twin_q_loss
from sb3_tap.common.offline_algorithm import DatasetLike, OfflineAlgorithm
from sb3_tap.common.policies import OfflinePolicy, PlanningState
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.common.schedules import LR_SCHEDULES, check_warmup, stage_learning_rate, warmup_updates
from sb3_tap.common.settings import check_choice, is_integer, is_number
from sb3_tap.common.updates import gradient_step
from sb3_tap.data import EpisodeData, TrajectoryWindows, Transitions, WindowSegments
from sb3_tap.data.windows import REWARD_STATS, TERMINAL_REWARDS
from sb3_tap.tap.planning import PlannerConfig
from sb3_tap.tap.policies import TAPPolicy


def _check_prior_start(prior_start: float | int) -> None:
    """A fraction in (0, 1) of the first ``learn``, or an update number >= 1 (an int: 1 and 1.0 differ)."""
    if not is_number(prior_start):
        raise ValueError(f"prior_start must be a fraction in (0, 1) or an update number >= 1, got {prior_start!r}")
    if isinstance(prior_start, float | np.floating) and not 0.0 < prior_start < 1.0:
        raise ValueError(f"prior_start as a fraction of the first learn must be in (0, 1), got {prior_start}")
    if is_integer(prior_start) and prior_start < 1:
        raise ValueError(f"prior_start as an update number must be >= 1 (the VQ-VAE trains first), got {prior_start}")


#: How the VQ-VAE's reconstruction errors are averaged: "group" (each of s, a, r, V over its columns, the four summed
#: with a weighted by action_weight) or "column" (the reference's single weighted mean over all s, a, r, V columns).
LOSS_WEIGHTINGS = ("group", "column")


def _check_training_options(
    learning_rate: float | Schedule,
    learning_rate_schedule: str,
    warmup: float | int,
    termination_oversampling: float,
    first_action_weight: float,
) -> None:
    check_choice("learning_rate_schedule", learning_rate_schedule, LR_SCHEDULES)
    check_warmup(warmup)
    if learning_rate_schedule == "constant" and warmup != 0:
        raise ValueError(f"warmup applies to learning_rate_schedule='cosine' only, got warmup={warmup!r} with 'constant'")
    if learning_rate_schedule == "cosine" and not is_number(learning_rate):
        raise ValueError(
            "learning_rate_schedule='cosine' schedules a constant learning_rate itself: "
            f"expected a number, got {learning_rate!r}"
        )
    if not is_number(termination_oversampling) or not math.isfinite(termination_oversampling) or termination_oversampling < 1:
        raise ValueError(f"termination_oversampling must be a finite number >= 1, got {termination_oversampling!r}")
    if not is_number(first_action_weight) or not math.isfinite(first_action_weight) or first_action_weight <= 0:
        raise ValueError(f"first_action_weight must be a finite number > 0, got {first_action_weight!r}")


#: Polyak coefficient of the value critic's target Q networks (IQL's).
CRITIC_TAU = 0.005


def _check_critic_options(
    value_critic: bool,
    critic_expectile: float,
    critic_updates: int,
    critic_batch_size: int,
    critic_learning_rate: float,
    prior_advantage_temperature: float,
    prior_advantage_max_weight: float,
    planning: PlannerConfig,
) -> None:
    if not isinstance(value_critic, bool | np.bool_):
        raise ValueError(f"value_critic must be True or False, got {value_critic!r}")
    if not is_number(critic_expectile) or not 0.0 < critic_expectile < 1.0:
        raise ValueError(f"critic_expectile must be a number in (0, 1), got {critic_expectile!r}")
    for name, value in (("critic_updates", critic_updates), ("critic_batch_size", critic_batch_size)):
        if not is_integer(value) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not is_number(critic_learning_rate) or not math.isfinite(critic_learning_rate) or critic_learning_rate <= 0:
        raise ValueError(f"critic_learning_rate must be a finite number > 0, got {critic_learning_rate!r}")
    for name, value, low in (
        ("prior_advantage_temperature", prior_advantage_temperature, "0"),
        ("prior_advantage_max_weight", prior_advantage_max_weight, "1"),
    ):
        if not is_number(value) or not math.isfinite(value) or value < float(low):
            raise ValueError(f"{name} must be a finite number >= {low}, got {value!r}")
    if prior_advantage_temperature > 0 and not value_critic:
        raise ValueError(
            f"prior_advantage_temperature={prior_advantage_temperature} weights the prior's windows by the value "
            "critic's advantage: expected value_critic=True with it, got value_critic=False"
        )
    uses = planning.critic_settings()
    if uses and not value_critic:
        raise ValueError(f"{uses[0]} plans with the value critic: expected value_critic=True with it, got value_critic=False")


class TAP(OfflineAlgorithm):
    """Trajectory Autoencoding Planner.

    :param policy: ``"MlpPolicy"`` or a :class:`TAPPolicy` subclass; network sizes go in ``policy_kwargs``
        (``n_layer``, ``n_head``, ``n_embd``, ``dropout``, ``n_codes``, ``code_dim``, ...)
    :param dataset: Minari id, list of ids (concatenated) or ``MinariDataset``
    :param env: optional evaluation env (its spaces must match the dataset's)
    :param learning_rate: AdamW learning rate of both stages (the peak rate under ``learning_rate_schedule="cosine"``)
    :param batch_size: minibatch size
    :param sequence_length: training window T in steps (a multiple of ``latent_step``)
    :param latent_step: steps per latent code L
    :param discount: discount of the values (returns-to-go) and of the planning objective
    :param termination_penalty: reward added at true terminations (-100 for locomotion, None for Adroit/AntMaze)
    :param prior_start: update at which the prior stage starts: an int, or a fraction of the first ``learn``'s total
    :param action_weight: weight of the action reconstruction loss
    :param first_action_weight: extra weight of the action error at each window's first step, the step the planner
        executes (the decoder is conditioned on the current state there): that step's action error counts this many
        times in the action loss, the other steps once (1: every step alike, the paper's and the reference's)
    :param commitment_weight: weight of the VQ commitment loss
    :param max_grad_norm: gradient-norm clip
    :param terminal_reward: how ``termination_penalty`` meets the reward of a true terminal step: "add" it (default) or
        "set" the reward to it (the reference implementation)
    :param reward_stats: what the reward normalisation is fitted on: "with_penalty", the penalised rewards (default), or
        "without_penalty", the dataset's rewards before the penalty (the reference); values always come from the
        penalised rewards, with their own statistics
    :param loss_weighting: the VQ-VAE reconstruction loss: "group" (default: s, a, r, V each averaged over its columns,
        summed with a times ``action_weight``) or "column" (the reference: one mean over the real tokens of
        ``sum_c w_c err_c / n_columns`` over the s, a, r, V columns, with w = ``action_weight`` on a and 1 elsewhere)
    :param learning_rate_schedule: "constant" (default: ``learning_rate`` as given, an SB3 schedule included, over the
        progress of each ``learn``) or "cosine": each stage (VQ-VAE: updates [0, prior start), prior: [prior start,
        the first learn's total)) warms up linearly over ``warmup`` updates to ``learning_rate``, then decays by a
        cosine to 0.1 ``learning_rate`` at its last update (the reference's per-stage warm-up + cosine schedule, with
        its 0.1 floor reached at the stage's end); resumed learns continue it, updates past the end keep 0.1
        ``learning_rate`` (``sb3_tap.common.schedules.stage_learning_rate``). Not ``lr_schedule``: SB3 uses that name
    :param warmup: warm-up of each stage under "cosine": a number of updates (int) or a fraction of the stage (float)
    :param termination_oversampling: windows whose real steps include the terminal step of a terminated (not truncated)
        episode are drawn with this weight relative to the others (1: uniform, today's draws), in the VQ-VAE stage and
        in the prior stage's code sampler alike (the prior sees the windows the encoder was trained on); the reference
        samples uniformly
    :param flag_truncations: whether the padding after a truncated episode has the past-end flag 1 like that after a
        termination (default); with False it keeps flag 0 and is left out of the flag loss, so only true terminations
        teach the flag (the reference flags every episode end)
    :param value_critic: also train an expectile value critic (IQL's V(s) and twin Q(s, a), on the dataset's
        transitions with the windows' rewards, termination penalty included, and ``discount``) alongside both stages,
        for the planning settings that use it: ``bootstrap="critic"``, ``planner="critic"``, ``first_action_advantage``
        (not in the paper: its value is the decoded return-to-go). Its sizes:
        ``policy_kwargs=dict(critic_net_arch=[256, 256])``
    :param critic_expectile: expectile of the critic's value regression (IQL's 0.7 for locomotion)
    :param critic_updates: critic updates per update of ``learn`` (each on its own minibatch)
    :param critic_batch_size: transitions per critic minibatch
    :param critic_learning_rate: Adam learning rate of the critic (constant)
    :param prior_advantage_temperature: inverse temperature beta of advantage-weighted prior training (0: every window
        weighs the same, the paper's maximum likelihood; > 0 needs ``value_critic``): each window's cross-entropy is
        weighted by ``min(exp(beta A), prior_advantage_max_weight)`` (IQL's policy-extraction weights, normalised over
        the minibatch), with A the n-step advantage of the window's real steps under the critic, in units of the
        critic's value scale: their discounted rewards plus the discounted V after them, minus V of the first state.
        The weights are taken with the critic as it is when the prior stage starts (the codes are taken then, too), so
        the prior's candidates lean towards the segments that did better than the behaviour's expectile there; a learn
        resumed from a file saved within the prior stage takes them again, with the critic it has then (the codes and
        weights are not saved), so it does not continue exactly as the uninterrupted run
    :param prior_advantage_max_weight: the largest weight of a window under ``prior_advantage_temperature``
    :param horizon: planning horizon H in steps (a multiple of L)
    :param beam_width: beam width B
    :param expansion: expansion factor E
    :param ood_weight: alpha of the OOD penalty
    :param prob_threshold: beta of the OOD penalty
    :param planner: "beam", "prior" (direct sampling), "uniform" or "critic" (the first code only, ``n_samples`` prior
        draws ranked by the value critic's Q(s, a_1); needs ``value_critic``); see :data:`sb3_tap.tap.planning.PLANNERS`
    :param n_samples: sequences (first codes for "critic") of the sampling planners
    :param without_replacement: sample distinct codes
    :param use_cache: key/value caches during planning
    :param ood_threshold: where the OOD penalty starts: "cumulative" (n ln beta after n codes), "horizon" (the reference
        implementation's (H / L) ln beta at every step), "entropy" (relative to a typical draw of the prior) or "none"
        (alpha ln p on every candidate); see
        :data:`sb3_tap.tap.planning.OOD_THRESHOLDS`
    :param float32_objective: under ``mixed_precision``, compute the prior's logits and the objective's columns in
        float32
    :param stream_per_decision: deterministic planning derives its random stream from (``planning_seed``, env, decision)
        instead of reusing ``planning_seed`` at every decision
    :param first_action_average: the executed first action is the mean of the first actions of this many best distinct
        first codes (1: the best plan's, the paper's); see :class:`~sb3_tap.tap.planning.PlannerConfig`
    :param bootstrap: the value after a candidate's decoded steps: "decoded" (the decoder's value column, the paper's)
        or "critic" (the value critic at the last decoded state; needs ``value_critic``; measured on 4 hopper models,
        20 paired episodes each: +36.6, -54.0, -36.4 and +0.6 points, so no default uses it; study README, section
        11); see :data:`sb3_tap.tap.planning.BOOTSTRAPS`
    :param first_action_advantage: weight w of the value critic's advantage of a candidate's decoded first action,
        ``w * (Q(s, a_1) - V(s))``, added to every candidate's objective (0: the paper's objective; needs
        ``value_critic``); see :class:`~sb3_tap.tap.planning.PlannerConfig`
    :param replan_every: execute this many actions of a plan before planning again (1: replan every step); the plans
        being executed travel in the ``state`` that ``predict`` returns (pass it back, as ``evaluate_policy`` does)
    :param planning_seed: seed of the planner under ``deterministic=True``
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
        (``mixed_precision``, ``tensorboard_log``, ``verbose``, ``device``, ``seed``, ...)
    """

    policy_aliases: ClassVar[dict[str, type[OfflinePolicy]]] = {"MlpPolicy": TAPPolicy}
    planning_settings: ClassVar[tuple[str, ...]] = TAPPolicy.planning_setting_names()
    #: arguments TAP hands its policy itself: in policy_kwargs they would clash
    policy_arguments: ClassVar[tuple[str, ...]] = (
        "latent_step",
        "sequence_length",
        "planning",
        "planner",
        "planning_seed",
        "replan_every",
        "mixed_precision",
        "value_critic",
        "critic_learning_rate",
    )
    policy: TAPPolicy

    def __init__(
        self,
        policy: str | type[TAPPolicy] = "MlpPolicy",
        dataset: DatasetLike | None = None,
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 2e-4,
        batch_size: int = 512,
        sequence_length: int = 24,
        latent_step: int = 3,
        discount: float = 0.99,
        termination_penalty: float | None = None,
        prior_start: float | int = 0.5,
        action_weight: float = 5.0,
        first_action_weight: float = 1.0,
        commitment_weight: float = 1.0,
        max_grad_norm: float = 1.0,
        terminal_reward: str = "add",
        reward_stats: str = "with_penalty",
        loss_weighting: str = "group",
        learning_rate_schedule: str = "constant",
        warmup: float | int = 0.0,
        termination_oversampling: float = 1.0,
        flag_truncations: bool = True,
        value_critic: bool = False,
        critic_expectile: float = 0.7,
        critic_updates: int = 2,
        critic_batch_size: int = 256,
        critic_learning_rate: float = 3e-4,
        prior_advantage_temperature: float = 0.0,
        prior_advantage_max_weight: float = 100.0,
        horizon: int = 15,
        beam_width: int = 64,
        expansion: int = 4,
        ood_weight: float = 500.0,
        prob_threshold: float = 0.05,
        planner: str = "beam",
        n_samples: int = 2048,
        without_replacement: bool = False,
        use_cache: bool = True,
        ood_threshold: str = "cumulative",
        float32_objective: bool = False,
        stream_per_decision: bool = False,
        first_action_average: int = 1,
        bootstrap: str = "decoded",
        first_action_advantage: float = 0.0,
        replan_every: int = 1,
        planning_seed: int = 0,
        **kwargs: Any,
    ) -> None:
        self.sequence_length, self.latent_step = sequence_length, latent_step
        self.discount, self.termination_penalty = discount, termination_penalty
        _check_prior_start(prior_start)
        self.prior_start = prior_start
        self.action_weight, self.commitment_weight, self.max_grad_norm = action_weight, commitment_weight, max_grad_norm
        check_choice("terminal_reward", terminal_reward, TERMINAL_REWARDS)
        check_choice("reward_stats", reward_stats, REWARD_STATS)
        check_choice("loss_weighting", loss_weighting, LOSS_WEIGHTINGS)
        if not isinstance(flag_truncations, bool | np.bool_):
            raise ValueError(f"flag_truncations must be True or False, got {flag_truncations!r}")
        _check_training_options(learning_rate, learning_rate_schedule, warmup, termination_oversampling, first_action_weight)
        self.first_action_weight = first_action_weight
        self.terminal_reward, self.reward_stats, self.loss_weighting = terminal_reward, reward_stats, loss_weighting
        self.learning_rate_schedule, self.warmup = learning_rate_schedule, warmup
        self.termination_oversampling, self.flag_truncations = termination_oversampling, bool(flag_truncations)
        planning = PlannerConfig(
            horizon=horizon,
            beam_width=beam_width,
            expansion=expansion,
            discount=discount,
            ood_weight=ood_weight,
            prob_threshold=prob_threshold,
            planner=planner,
            n_samples=n_samples,
            without_replacement=without_replacement,
            use_cache=use_cache,
            ood_threshold=ood_threshold,
            float32_objective=float32_objective,
            stream_per_decision=stream_per_decision,
            first_action_average=first_action_average,
            bootstrap=bootstrap,
            first_action_advantage=first_action_advantage,
        )
        _check_critic_options(
            value_critic,
            critic_expectile,
            critic_updates,
            critic_batch_size,
            critic_learning_rate,
            prior_advantage_temperature,
            prior_advantage_max_weight,
            planning,
        )
        self.value_critic, self.critic_expectile = bool(value_critic), critic_expectile
        self.critic_updates, self.critic_batch_size = int(critic_updates), int(critic_batch_size)
        self.critic_learning_rate = critic_learning_rate
        self.prior_advantage_temperature = prior_advantage_temperature
        self.prior_advantage_max_weight = prior_advantage_max_weight
        # handed to the policy when it is built (OfflineAlgorithm._restore_planning_state): it holds them from then on
        self._planning_state = PlanningState(planning, {"replan_every": replan_every, "planning_seed": planning_seed})
        self.prior_start_update: int | None = None
        #: One past the prior stage's last update under the "cosine" schedule (the first learn's total that exceeds
        #: ``prior_start_update``); the VQ-VAE stage ends at ``prior_start_update``.
        self.schedule_end_update: int | None = None
        self._code_sampler: ArraySampler | None = None
        self._critic_sampler: ArraySampler | None = None
        self._segments: WindowSegments | None = None  # the windows as episode segments, for the prior's weights
        super().__init__(policy, dataset, env, learning_rate=learning_rate, batch_size=batch_size, **kwargs)

    # -- model and data -----------------------------------------------------------------------------------------------

    def _make_policy(self) -> TAPPolicy:
        if self.sequence_length < 1 or self.sequence_length % self.latent_step != 0:
            raise ValueError(
                f"sequence_length must be a positive multiple of latent_step={self.latent_step}, got {self.sequence_length}"
            )
        clashes = sorted(set(self.policy_arguments) & set(self.policy_kwargs))
        if clashes:
            raise ValueError(
                f"policy_kwargs may not set {', '.join(clashes)}: pass them to TAP itself (TAP({clashes[0]}=...))"
            )
        return self.policy_class(
            self.observation_space,
            self.action_space,
            self.lr_schedule,
            latent_step=self.latent_step,
            sequence_length=self.sequence_length,
            mixed_precision=self.mixed_precision,
            value_critic=self.value_critic,
            critic_learning_rate=self.critic_learning_rate,
            **self.policy_kwargs,
        )

    def _legacy_planning_state(self) -> dict[str, Any] | None:
        """Files saved before the policy held the settings: the algorithm's planner_config, replan_every, planning_seed."""
        if "planner_config" not in self.__dict__:
            return None
        state = {"planning": self.__dict__.pop("planner_config")}
        for name in ("replan_every", "planning_seed"):
            if name in self.__dict__:
                state[name] = self.__dict__.pop(name)
        return state

    @property
    def planner_config(self) -> PlannerConfig:
        """Deprecated name of :attr:`planning`."""
        warnings.warn("TAP.planner_config is deprecated, use planning", DeprecationWarning, stacklevel=2)
        return self.policy.planning

    @property
    def replan_every(self) -> int:
        """Actions of a plan each env executes before it plans again (the policy's; :meth:`set_planning` changes it)."""
        return self.policy.replan_every

    @property
    def planning_seed(self) -> int:
        """Seed of the planner under ``deterministic=True`` (the policy's; :meth:`set_planning` changes it)."""
        return self.policy.planning_seed

    def _make_sampler(self, episodes: EpisodeData) -> ArraySampler:
        stats = self.policy.normalization() if self._normalization_fitted else None
        windows = TrajectoryWindows(
            episodes,
            self.sequence_length,
            self.latent_step,
            self.discount,
            self.termination_penalty,
            terminal_reward=self.terminal_reward,
            reward_stats=self.reward_stats,
            flag_truncations=self.flag_truncations,
            stats=stats,
        )
        if not self._normalization_fitted:
            self.policy.set_normalization(windows.stats)
        if self.value_critic:
            self._critic_sampler = self._make_critic_sampler(episodes, windows)
            self._segments = windows.segments()
        arrays = {"tokens": windows.tokens, "mask": windows.mask}
        if not self.flag_truncations:  # all ones otherwise: the default keeps today's unmasked flag loss
            arrays["flag_mask"] = windows.flag_mask
        weights = None
        if self.termination_oversampling != 1:  # None keeps today's uniform draws exactly
            if not windows.window_terminations.any():
                warnings.warn(
                    f"termination_oversampling={self.termination_oversampling} but no episode of the dataset terminates: "
                    "windows are drawn uniformly",
                    stacklevel=2,
                )
            weights = np.where(windows.window_terminations, float(self.termination_oversampling), 1.0)
        return ArraySampler(arrays, self.device, windows.starts, self.sequence_length, weights=weights)

    def _make_critic_sampler(self, episodes: EpisodeData, windows: TrajectoryWindows) -> ArraySampler:
        """The value critic's transitions: states and actions in the token normalisation (the planner feeds it decoded
        states), the windows' rewards (termination penalty included) over the value column's std."""
        assert self.policy.critic is not None
        stats = self.policy.normalization()
        if not self._normalization_fitted:
            self.policy.critic.value_scale.fill_(float(stats.value_std))
        scale = float(self.policy.critic.value_scale)
        transitions = Transitions.from_episodes(episodes)
        arrays = {
            "observations": stats.normalize_observation(transitions.observations),
            "actions": stats.normalize_action(transitions.actions),
            "rewards": windows.rewards / scale,
            "next_observations": stats.normalize_observation(transitions.next_observations),
            "terminations": transitions.terminations,
        }
        return ArraySampler({k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}, self.device)

    def set_dataset(self, dataset: DatasetLike) -> None:
        super().set_dataset(dataset)
        self._code_sampler = None  # the prior's codes were those of the old dataset's windows
        self._critic_sampler = self._segments = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_code_sampler", "_critic_sampler", "_segments"]

    # -- training -----------------------------------------------------------------------------------------------------

    def _setup_learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> tuple[int, Any]:
        total, callback = super()._setup_learn(total_timesteps, *args, **kwargs)
        if self.prior_start_update is None or self.num_timesteps == 0:
            start = self.prior_start
            self.prior_start_update = round(start * total) if isinstance(start, float) else int(start)
            self.schedule_end_update = total
        elif self.schedule_end_update is None or self.schedule_end_update <= self.prior_start_update:
            # the first learn ended before the prior stage: the prior's schedule spans the first learn that reaches it
            self.schedule_end_update = total
        if self.learning_rate_schedule == "cosine":
            prior_length = self.schedule_end_update - self.prior_start_update
            for stage, length in (("VQ-VAE", self.prior_start_update), ("prior", prior_length)):
                if 0 < length <= warmup_updates(self.warmup, length):
                    warnings.warn(
                        f"warmup={self.warmup} covers the whole {stage} stage ({length} updates): its rate never decays",
                        stacklevel=3,
                    )
        if self.prior_start_update >= total:
            warnings.warn(
                f"the prior stage starts at update {self.prior_start_update} but this learn() ends at update {total}: "
                "the prior is not trained, and planning samples from an untrained prior until a later learn() trains it",
                stacklevel=3,
            )
        return total, callback

    @property
    def in_prior_stage(self) -> bool:
        return self.prior_start_update is not None and self.num_timesteps >= self.prior_start_update

    def _next_batch(self) -> dict[str, torch.Tensor]:
        if not self.in_prior_stage:
            self._code_sampler = None  # the encoder is training: codes taken before this update are stale
            return super()._next_batch()
        if self._code_sampler is None:
            self._code_sampler = self._encode_dataset()
        return self._code_sampler.sample(self.batch_size, self._generator)

    @torch.no_grad()
    def _encode_dataset(self, chunk: int = 2048) -> ArraySampler:
        """Codes the frozen encoder assigns to every training window, with each window's first state."""
        sampler = self._training_sampler()
        assert sampler.starts is not None
        self.policy.set_training_mode(False)
        tokens, codes = sampler.arrays["tokens"], []
        for begin in range(0, len(sampler), chunk):
            rows = sampler.starts[begin : begin + chunk, None] + sampler.offsets
            with self.autocast():
                codes.append(self.policy.vqvae.quantizer.nearest(self.policy.vqvae.encode(tokens[rows])))
        observations = tokens[sampler.starts, : self.policy.obs_dim]
        arrays = {"observations": observations.cpu().numpy(), "codes": torch.cat(codes).cpu().numpy()}
        if self.prior_advantage_temperature > 0:
            arrays["loss_weights"] = self._prior_loss_weights(chunk)
        # one entry per window, in the windows' order: the same termination_oversampling weights apply
        return ArraySampler(arrays, self.device, weights=sampler.weights)

    @torch.no_grad()
    def _prior_loss_weights(self, chunk: int) -> np.ndarray:
        """Every window's weight in the prior's loss (``prior_advantage_temperature``): the clipped exponential of its
        segment's n-step advantage under the critic, in the critic's value units (its networks' outputs)."""
        critic = self.policy.critic
        if critic is None:
            raise ValueError(
                f"prior_advantage_temperature={self.prior_advantage_temperature} weights the prior's windows by the "
                "value critic's advantage: expected a model with a value critic, got none (value_critic=True, or "
                "add_value_critic())"
            )
        if self._critic_sampler is None or self._segments is None:
            self._sampler = None  # rebuilt with the critic's transitions and the windows' segments
            self._training_sampler()
        transitions, segments = self._critic_sampler, self._segments
        assert transitions is not None and segments is not None
        last = torch.as_tensor(segments.last, device=self.device)
        first_values, after_values = [], []
        for begin in range(0, len(last), chunk):
            rows = last[begin : begin + chunk]
            first_values.append(critic.v(transitions.arrays["observations"][begin : begin + chunk]).float().cpu())
            alive = 1.0 - transitions.arrays["terminations"][rows]
            after_values.append((alive * critic.v(transitions.arrays["next_observations"][rows]).float()).cpu())
        first, after = torch.cat(first_values).double().numpy(), torch.cat(after_values).double().numpy()
        scale = float(critic.value_scale)
        advantage = segments.returns / scale + self.discount ** segments.steps.astype(np.float64) * after - first
        weights = advantage_weights(
            torch.as_tensor(advantage), self.prior_advantage_temperature, self.prior_advantage_max_weight
        )
        return weights.float().numpy()

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        metrics = self._prior_step(batch) if "codes" in batch else self._vqvae_step(batch)
        if self.value_critic:
            metrics.update(self._critic_step())
        return metrics

    def _optimize(self, loss: torch.Tensor, optimizer: torch.optim.Optimizer, module: torch.nn.Module) -> torch.Tensor:
        stage_end = self.schedule_end_update
        if self.learning_rate_schedule == "cosine" and self.prior_start_update is not None and stage_end is not None:
            # SB3's schedules follow the progress of one learn; each stage here has its own, counted in updates
            start, end = (self.prior_start_update, stage_end) if self.in_prior_stage else (0, self.prior_start_update)
            peak = self.lr_schedule(1.0)  # the constant learning_rate (checked on construction)
            rate = stage_learning_rate(self.num_timesteps, start, end, peak, self.warmup)
            self.logger.record("train/learning_rate", rate)
            update_learning_rate(optimizer, rate)
        else:  # also a train_step outside learn (no stages known yet)
            self._update_learning_rate(optimizer)
        return gradient_step(optimizer, loss, clip=module, max_grad_norm=self.max_grad_norm)

    def _vqvae_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        tokens, mask = batch["tokens"], batch["mask"]
        with self.autocast():
            out = self.policy.vqvae(tokens)
        reconstruction = out.reconstruction.float()
        slices = self.policy.layout.slices()
        n_real = mask.sum().clamp(min=1.0)
        losses, errors = {}, {}
        for name in ("observation", "action", "reward", "value"):
            columns = slices[name]
            errors[name] = (reconstruction[..., columns] - tokens[..., columns]).pow(2).mean(-1)
            losses[name] = (errors[name] * mask).sum() / n_real
        # the planner executes only the first step's action: first_action_weight counts its error more (1: no change)
        step_weights = torch.ones(tokens.shape[1], device=tokens.device)
        step_weights[0] = self.first_action_weight
        if self.loss_weighting == "group":
            action_loss = losses["action"]
            if self.first_action_weight != 1:
                action_loss = (errors["action"] * step_weights * mask).sum() / n_real
            reconstruction_loss = losses["observation"] + self.action_weight * action_loss + losses["reward"] + losses["value"]
        else:
            # one mean over the s, a, r, V columns of every real token, a weighted: a wide state no longer counts as
            # much as the single reward column
            columns = slice(0, slices["value"].stop)
            weights = torch.ones(tokens.shape[1], columns.stop, device=tokens.device)
            weights[:, slices["action"]] = self.action_weight * step_weights[:, None]
            error = ((reconstruction[..., columns] - tokens[..., columns]).pow(2) * weights).mean(-1)
            reconstruction_loss = (error * mask).sum() / n_real
        flag = slices["flag"]
        if "flag_mask" in batch:  # flag_truncations=False: the padding after truncations is no flag target
            flag_mask = batch["flag_mask"]
            bce = F.binary_cross_entropy_with_logits(reconstruction[..., flag], tokens[..., flag], reduction="none")
            flag_loss = (bce[..., 0] * flag_mask).sum() / flag_mask.sum().clamp(min=1.0)
        else:
            flag_loss = F.binary_cross_entropy_with_logits(reconstruction[..., flag], tokens[..., flag])
        loss = reconstruction_loss + flag_loss + self.commitment_weight * out.commitment
        grad_norm = self._optimize(loss, self.policy.optimizer, self.policy.vqvae)
        return {
            "train/vqvae_loss": loss.detach(),
            "train/reconstruction_loss": reconstruction_loss.detach(),
            **{f"train/reconstruction_{name}": value.detach() for name, value in losses.items()},
            "train/flag_loss": flag_loss.detach(),
            "train/commitment_loss": out.commitment.detach(),
            "train/codebook_perplexity": out.codebook_stats["perplexity"],
            "train/codebook_usage": out.codebook_stats["code_usage"],
            "train/grad_norm": grad_norm.detach(),
        }

    def _prior_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        with self.autocast():
            loss = self.policy.prior.loss(batch["observations"], batch["codes"], batch.get("loss_weights"))
        grad_norm = self._optimize(loss, self.policy.prior_optimizer, self.policy.prior)
        metrics: dict[str, torch.Tensor | float] = {
            "train/prior_loss": loss.detach(),
            "train/prior_grad_norm": grad_norm.detach(),
        }
        if "loss_weights" in batch:  # the minibatch's effective sample size, as a fraction of its windows
            weights = batch["loss_weights"]
            metrics["train/prior_weight_ess"] = (weights.sum().square() / (len(weights) * weights.square().sum())).detach()
        return metrics

    def reset_prior(
        self, prior_advantage_temperature: float | None = None, prior_advantage_max_weight: float | None = None
    ) -> None:
        """Give a model trained past its prior stage's start a freshly initialised prior (and prior optimizer), and
        rewind ``num_timesteps`` to that start: ``learn(n - prior_start_update, reset_num_timesteps=False)`` then trains
        the prior stage again on the same VQ-VAE, with the stage's own learning-rate schedule (a training A/B of the
        prior alone). The value critic keeps its weights and trains on during that learn (so it has had more updates
        than in the original run); the codes are taken again from the frozen encoder.

        :param prior_advantage_temperature: the retrained prior's (None: the model's); checked like TAP's argument
        :param prior_advantage_max_weight: the retrained prior's largest window weight (None: the model's)
        """
        start = self.prior_start_update
        if start is None or self.num_timesteps < start:
            raise ValueError(
                "reset_prior retrains the prior stage: expected a model trained up to its prior stage's start (update "
                f"{start}), got num_timesteps={self.num_timesteps}"
            )
        temperature = self.prior_advantage_temperature if prior_advantage_temperature is None else prior_advantage_temperature
        max_weight = self.prior_advantage_max_weight if prior_advantage_max_weight is None else prior_advantage_max_weight
        _check_critic_options(
            self.value_critic,
            self.critic_expectile,
            self.critic_updates,
            self.critic_batch_size,
            self.critic_learning_rate,
            temperature,
            max_weight,
            self.policy.planning,
        )
        self.prior_advantage_temperature, self.prior_advantage_max_weight = temperature, max_weight
        self.policy.reset_prior()
        self.num_timesteps, self._code_sampler = start, None

    def add_value_critic(self, net_arch: list[int] | None = None) -> None:
        """Give a model trained without one a fresh value critic (``value_critic=True`` from now on; saved with the
        model). The critic is independent of the VQ-VAE and the prior, so :meth:`train_value_critic` can then fit it
        to the dataset without changing what the model plans with under ``bootstrap="decoded"``.

        :param net_arch: hidden sizes of its Q and V networks (default: IQL's 256 x 256)
        """
        if self.policy.critic is not None:
            raise ValueError("this model already has a value critic: expected a model trained with value_critic=False")
        self.policy.critic_learning_rate = self.critic_learning_rate
        critic = self.policy.build_critic(net_arch if net_arch is not None else [256, 256])
        critic.value_scale.fill_(float(self.policy.normalization().value_std))
        self.value_critic = True
        self._sampler = self._critic_sampler = None  # the next minibatch builds the critic's transitions with the windows

    def train_value_critic(self, n_updates: int) -> dict[str, float]:
        """Train only the value critic, ``n_updates`` times ``critic_updates`` updates, on the model's dataset (e.g.
        after :meth:`add_value_critic`); returns the last update's losses.

        :param n_updates: how many critic steps (each of ``critic_updates`` minibatches)
        """
        if not is_integer(n_updates) or n_updates < 1:
            raise ValueError(f"n_updates must be an integer >= 1, got {n_updates!r}")
        if self.policy.critic is None:
            raise ValueError("this model has no value critic: expected value_critic=True (or call add_value_critic first)")
        metrics: dict[str, torch.Tensor | float] = {}
        for _ in range(int(n_updates)):
            metrics = self._critic_step()
        return {name: float(value) for name, value in metrics.items()}

    def _critic_step(self) -> dict[str, torch.Tensor | float]:
        """``critic_updates`` updates of the value critic, each on a fresh minibatch of transitions (in float32: the
        networks are small)."""
        if self._critic_sampler is None:
            self._training_sampler()  # builds the critic's transitions with the windows (outside learn, too)
        assert self._critic_sampler is not None and self.policy.critic is not None
        critic = self.policy.critic
        for _ in range(self.critic_updates):
            batch = self._critic_sampler.sample(self.critic_batch_size, self._generator)
            with torch.no_grad():
                target_q = critic.q_target.min_q(batch["observations"], batch["actions"])
            value, value_loss = self._update_critic_value(batch["observations"], target_q)
            with torch.no_grad():  # the Q target uses the updated value, as IQL's
                next_value = critic.v(batch["next_observations"])
            q_loss = self._update_critic_q(batch, next_value)
            polyak_update(critic.q.parameters(), critic.q_target.parameters(), CRITIC_TAU)
        return {
            "train/critic_value_loss": value_loss.detach(),
            "train/critic_q_loss": q_loss.detach(),
            "train/critic_value_mean": value.detach().mean() * critic.value_scale,
        }

    def _update_critic_value(self, obs: torch.Tensor, target_q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """V: expectile regression towards the target critics' minimum on dataset actions; returns ``(V(s), loss)``."""
        assert self.policy.critic is not None
        value = self.policy.critic.v(obs)
        loss = expectile_loss(target_q - value, self.critic_expectile)
        gradient_step(self.policy.critic_v_optimizer, loss)
        return value, loss

    def _update_critic_q(self, batch: dict[str, torch.Tensor], next_value: torch.Tensor) -> torch.Tensor:
        """Q: the one-step target through V(s'), never through an action outside the data; returns the loss."""
        assert self.policy.critic is not None
        target = td_target(batch["rewards"], batch["terminations"], next_value, self.discount)
        loss = twin_q_loss(self.policy.critic.q(batch["observations"], batch["actions"]), target)
        gradient_step(self.policy.critic_q_optimizer, loss)
        return loss

    # -- acting -------------------------------------------------------------------------------------------------------

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Plan for one observation or a batch (one per env) and return the action(s) to execute and the next state.

        The policy's :meth:`TAPPolicy.predict` (how ``state`` and ``episode_start`` carry the plans of
        ``replan_every > 1`` between calls is described there), with the planning latency and predicted return logged.
        """
        before = self.policy.last_plan
        actions, state = self.policy.predict(observation, state, episode_start, deterministic)
        if self.policy.last_plan is not before:
            self._record_planning()
        return actions, state

    def _record_planning(self) -> None:
        """Planning latency and predicted return, averaged into the next logger dump (e.g. EvalCallback's)."""
        plan = self.policy.last_plan
        if plan is None or getattr(self, "_logger", None) is None:
            return
        self.logger.record_mean("eval/planning_latency_ms", 1000.0 * self.policy.last_planning_time)
        self.logger.record_mean("eval/predicted_return", float(plan.predicted_return.float().mean()))
