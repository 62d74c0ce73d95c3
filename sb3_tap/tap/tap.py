"""The Trajectory Autoencoding Planner (Jiang et al., "Efficient Planning in a Compact Latent Action Space").

Training has the paper's two stages, counted in gradient updates by ``learn``:
1. the state-conditional VQ-VAE on trajectory windows (masked MSE on s, a, r, V with action weight 5, BCE on the
   past-end flag, commitment loss), until update ``prior_start``;
2. the prior on the codes the frozen encoder gives every window (cross-entropy over K).

With ``value_critic=True`` (or a mapping of its options) an expectile value critic also trains through both stages, for
``bootstrap="critic"`` (:mod:`sb3_tap.tap.critic`, not in the paper).

``predict`` plans in the latent space (beam search by default) and executes the first action of the best plan
(or the next ``replan_every`` actions of it, carried between calls in SB3's ``state``: see :meth:`TAPPolicy.predict`).
The planning settings are the policy's (given in ``policy_kwargs``) and one object, the policy's (``model.planning``,
changed by ``set_planning``).

The score study's options measured as no gain or never measured (``first_action_weight``, the advantage-weighted prior
and ``reset_prior``, and the planning options listed in :mod:`sb3_tap.tap.planning`) are deleted; they are reproducible
at the git tag ``score-study-v1``, and a model file that uses one loads there (:data:`TAP.removed_settings`).
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import update_learning_rate

from sb3_tap.common.offline_algorithm import DatasetLike, OfflineAlgorithm
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.common.schedules import LR_SCHEDULES, check_warmup, stage_learning_rate, warmup_updates
from sb3_tap.common.settings import RemovedSettings, check_choice, is_integer, is_number
from sb3_tap.common.updates import gradient_step
from sb3_tap.data import EpisodeData, TrajectoryWindows
from sb3_tap.data.windows import REWARD_STATS, TERMINAL_REWARDS
from sb3_tap.tap.critic import (
    CRITIC_OPTIONS,
    ValueCriticOptions,
    ValueCriticTraining,
    critic_options_from_old_attributes,
    critic_transitions,
    value_critic_options,
)
from sb3_tap.tap.planning import PlannerConfig
from sb3_tap.tap.policies import TAPPolicy, check_tap_planning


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


def _call_form(dotted: str) -> str:
    """``policy_kwargs.horizon`` -> ``policy_kwargs=dict(horizon=...)``, ``gamma`` -> ``gamma=...``."""
    outer, _, inner = dotted.partition(".")
    return f"{outer}=dict({inner}=...)" if inner else f"{outer}=..."


class TAP(OfflineAlgorithm, ValueCriticTraining):
    """Trajectory Autoencoding Planner.

    :param policy: ``"MlpPolicy"`` or a :class:`TAPPolicy` subclass; network sizes and the planning settings go in
        ``policy_kwargs`` (``n_layer``, ``n_head``, ``n_embd``, ``dropout``, ``n_codes``, ``code_dim``, ...; ``horizon``,
        ``beam_width``, ``expansion``, ``ood_weight``, ``prob_threshold``, ``planner``, ``n_samples``, ``use_cache``,
        ``ood_threshold``, ``bootstrap``, ``replan_every``, ``planning_seed``: see :class:`TAPPolicy`), e.g.
        ``TAP("MlpPolicy", dataset, policy_kwargs=dict(n_embd=128, horizon=9, beam_width=16))``; ``set_planning``
        changes the planning settings after training
    :param dataset: Minari id, list of ids (concatenated) or ``MinariDataset``
    :param env: optional evaluation env (its spaces must match the dataset's)
    :param learning_rate: AdamW learning rate of both stages (the peak rate under ``learning_rate_schedule="cosine"``)
    :param batch_size: minibatch size
    :param sequence_length: training window T in steps (a multiple of ``latent_step``)
    :param latent_step: steps per latent code L
    :param gamma: discount of the values (returns-to-go) and so of the planning objective (handed to the policy)
    :param termination_penalty: reward added at true terminations (None, the default of every algorithm here: none;
        the paper's locomotion value, -100, is set by zoo_configs/tap.yml; Adroit and AntMaze use none)
    :param prior_start: update at which the prior stage starts: an int, or a fraction of the first ``learn``'s total
    :param action_weight: weight of the action reconstruction loss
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
    :param value_critic: also train an expectile value critic alongside both stages, for ``bootstrap="critic"``
        (:mod:`sb3_tap.tap.critic`; not in the paper): False (none), True (IQL's settings) or a mapping of some of
        ``expectile`` (0.7), ``updates`` (critic updates per update of ``learn``, each on its own minibatch: 2),
        ``batch_size`` (transitions per critic minibatch: 256) and ``learning_rate`` (Adam, constant: 3e-4); held as
        :class:`~sb3_tap.tap.critic.ValueCriticOptions` (or None). Its sizes:
        ``policy_kwargs=dict(critic_net_arch=[256, 256])``
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
        (``mixed_precision``, ``tensorboard_log``, ``verbose``, ``device``, ``seed``, ...)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": TAPPolicy}
    planning_settings: ClassVar[tuple[str, ...]] = TAPPolicy.planning_setting_names()
    #: arguments TAP hands its policy itself (from its own arguments): in policy_kwargs they would clash
    policy_arguments: ClassVar[tuple[str, ...]] = (
        "latent_step",
        "sequence_length",
        "gamma",
        "mixed_precision",
        "value_critic",
        "critic_learning_rate",
    )
    #: attributes deleted after the score study, with their former defaults (see :class:`RemovedSettings`); the
    #: algorithm's ``planner_config``, ``replan_every`` and ``planning_seed`` were the unreleased layout before
    #: ``_planning_state``. Renamed since: ``discount`` (now SB3's ``gamma``), and the value critic's
    #: ``value_critic`` flag with ``critic_expectile``, ``critic_updates``, ``critic_batch_size`` and
    #: ``critic_learning_rate`` (now one ``value_critic``: :class:`~sb3_tap.tap.critic.ValueCriticOptions` or None).
    removed_settings: ClassVar[RemovedSettings] = RemovedSettings(
        defaults={"first_action_weight": 1.0, "prior_advantage_temperature": 0.0, "prior_advantage_max_weight": 100.0},
        layouts=("planner_config", "replan_every", "planning_seed"),
        renamed={"discount": "gamma"},
        converters={"critic_expectile": critic_options_from_old_attributes},
    )
    #: former constructor arguments -> where they are now (a dotted name: an entry of a mapping argument), for the
    #: errors of code and zoo files written before (``python -m sb3_tap.zoo.migrate_configs`` rewrites run directories)
    moved_arguments: ClassVar[dict[str, str]] = {
        **{name: f"policy_kwargs.{name}" for name in TAPPolicy.planning_setting_names()},
        "discount": "gamma",
        **{f"critic_{name}": f"value_critic.{name}" for name in CRITIC_OPTIONS},
    }
    policy: TAPPolicy
    policy_class: type[TAPPolicy]

    def __init__(
        self,
        policy: str | type[TAPPolicy] = "MlpPolicy",
        dataset: DatasetLike | None = None,
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 2e-4,
        batch_size: int = 512,
        sequence_length: int = 24,
        latent_step: int = 3,
        gamma: float = 0.99,
        termination_penalty: float | None = None,
        prior_start: float | int = 0.5,
        action_weight: float = 5.0,
        commitment_weight: float = 1.0,
        max_grad_norm: float = 1.0,
        terminal_reward: str = "add",
        reward_stats: str = "with_penalty",
        loss_weighting: str = "group",
        learning_rate_schedule: str = "constant",
        warmup: float | int = 0.0,
        termination_oversampling: float = 1.0,
        flag_truncations: bool = True,
        value_critic: bool | Mapping[str, Any] = False,
        **kwargs: Any,
    ) -> None:
        moved = [name for name in kwargs if name in self.moved_arguments]
        if moved:
            expected = "; ".join(_call_form(self.moved_arguments[name]) for name in moved)
            raise TypeError(
                f"TAP takes no {', '.join(moved)}: expected {expected} (the planning settings are the policy's, the "
                "discount is SB3's gamma, the value critic's options one value_critic)"
            )
        if not is_integer(latent_step) or latent_step < 1:
            raise ValueError(f"latent_step must be an integer >= 1, got {latent_step!r}")
        if not is_integer(sequence_length) or sequence_length < 1 or sequence_length % latent_step != 0:
            raise ValueError(
                f"sequence_length must be a positive multiple of latent_step={latent_step}, got {sequence_length!r}"
            )
        self.sequence_length, self.latent_step = sequence_length, latent_step
        self.gamma, self.termination_penalty = gamma, termination_penalty
        _check_prior_start(prior_start)
        self.prior_start = prior_start
        self.action_weight, self.commitment_weight, self.max_grad_norm = action_weight, commitment_weight, max_grad_norm
        check_choice("terminal_reward", terminal_reward, TERMINAL_REWARDS)
        check_choice("reward_stats", reward_stats, REWARD_STATS)
        check_choice("loss_weighting", loss_weighting, LOSS_WEIGHTINGS)
        if not isinstance(flag_truncations, bool | np.bool_):
            raise ValueError(f"flag_truncations must be True or False, got {flag_truncations!r}")
        _check_training_options(learning_rate, learning_rate_schedule, warmup, termination_oversampling)
        self.terminal_reward, self.reward_stats, self.loss_weighting = terminal_reward, reward_stats, loss_weighting
        self.learning_rate_schedule, self.warmup = learning_rate_schedule, warmup
        self.termination_oversampling, self.flag_truncations = termination_oversampling, bool(flag_truncations)
        self.value_critic: ValueCriticOptions | None = value_critic_options(value_critic)
        self._check_planning_kwargs(policy, kwargs.get("policy_kwargs"))
        self.prior_start_update: int | None = None
        #: One past the prior stage's last update under the "cosine" schedule (the first learn's total that exceeds
        #: ``prior_start_update``); the VQ-VAE stage ends at ``prior_start_update``.
        self.schedule_end_update: int | None = None
        self._code_sampler: ArraySampler | None = None
        self._critic_sampler: ArraySampler | None = None
        super().__init__(policy, dataset, env, learning_rate=learning_rate, batch_size=batch_size, **kwargs)

    def _check_planning_kwargs(self, policy: str | type[TAPPolicy], policy_kwargs: Mapping[str, Any] | None) -> None:
        """Refuse planning settings in ``policy_kwargs`` that the policy would refuse, before the dataset loads or any
        network is built (:func:`~sb3_tap.tap.policies.check_tap_planning`, with this model's sizes)."""
        policy_kwargs = {} if policy_kwargs is None else policy_kwargs
        if not isinstance(policy_kwargs, Mapping):
            return  # SB3 reports it
        self._check_policy_kwargs_clashes(policy_kwargs)
        policy_class = self.policy_aliases.get(policy) if isinstance(policy, str) else policy
        if not (isinstance(policy_class, type) and issubclass(policy_class, TAPPolicy)):
            return
        parameters = inspect.signature(policy_class.__init__).parameters
        names = [name for name in policy_class.planning_setting_names() if name in parameters]
        # the policy constructor's defaults under what policy_kwargs give: the settings the policy will check
        settings = {name: policy_kwargs.get(name, parameters[name].default) for name in names}
        extras = {name: settings.pop(name) for name in policy_class.planning_extras if name in settings}
        config = PlannerConfig(**settings, gamma=self.gamma)
        check_tap_planning(config, extras, self.latent_step, self.sequence_length, self.value_critic is not None)

    # -- model and data -----------------------------------------------------------------------------------------------

    @classmethod
    def _check_policy_kwargs_clashes(cls, policy_kwargs: Mapping[str, Any] | None) -> None:
        """Refuse ``policy_kwargs`` entries TAP hands its policy itself (:data:`policy_arguments`)."""
        clashes = sorted(set(cls.policy_arguments) & set(policy_kwargs or ()))
        if clashes:
            where = {"critic_learning_rate": "value_critic=dict(learning_rate=...)"}
            raise ValueError(
                f"policy_kwargs may not set {', '.join(clashes)}: TAP hands them to its policy from its own arguments; "
                f"expected TAP({', '.join(where.get(name, f'{name}=...') for name in clashes)})"
            )

    def _make_policy(self) -> TAPPolicy:
        self._check_policy_kwargs_clashes(self.policy_kwargs)
        # a model file's value_critic may predate ValueCriticOptions (a flag): read as TAP's argument is
        self.value_critic = value_critic_options(self.value_critic)
        critic = self.value_critic
        return self.policy_class(
            self.observation_space,
            self.action_space,
            self.lr_schedule,
            latent_step=self.latent_step,
            sequence_length=self.sequence_length,
            gamma=self.gamma,
            mixed_precision=self.mixed_precision,
            value_critic=critic is not None,
            critic_learning_rate=critic.learning_rate if critic is not None else ValueCriticOptions().learning_rate,
            **self._policy_kwargs(),
        )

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
            self.gamma,
            self.termination_penalty,
            terminal_reward=self.terminal_reward,
            reward_stats=self.reward_stats,
            flag_truncations=self.flag_truncations,
            stats=stats,
        )
        if not self._normalization_fitted:
            self.policy.set_normalization(windows.stats)
        if self.value_critic:
            self._critic_sampler = critic_transitions(self.policy, episodes, windows, self._normalization_fitted)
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

    def set_dataset(self, dataset: DatasetLike) -> None:
        super().set_dataset(dataset)
        self._code_sampler = None  # the prior's codes were those of the old dataset's windows
        self._critic_sampler = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_code_sampler", "_critic_sampler"]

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
        # one entry per window, in the windows' order: the same termination_oversampling weights apply
        return ArraySampler(arrays, self.device, weights=sampler.weights)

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
        losses = {}
        for name in ("observation", "action", "reward", "value"):
            columns = slices[name]
            error = (reconstruction[..., columns] - tokens[..., columns]).pow(2).mean(-1)
            losses[name] = (error * mask).sum() / n_real
        if self.loss_weighting == "group":
            reconstruction_loss = (
                losses["observation"] + self.action_weight * losses["action"] + losses["reward"] + losses["value"]
            )
        else:
            # one mean over the s, a, r, V columns of every real token, a weighted: a wide state no longer counts as
            # much as the single reward column
            columns = slice(0, slices["value"].stop)
            weights = torch.ones(tokens.shape[1], columns.stop, device=tokens.device)
            weights[:, slices["action"]] = self.action_weight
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
            loss = self.policy.prior.loss(batch["observations"], batch["codes"])
        grad_norm = self._optimize(loss, self.policy.prior_optimizer, self.policy.prior)
        return {"train/prior_loss": loss.detach(), "train/prior_grad_norm": grad_norm.detach()}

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
