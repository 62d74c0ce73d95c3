"""TAP's policy: the VQ-VAE, the prior, the token normalisation and the latent planner behind ``predict``."""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_tap.common.expectile import ExpectileCritic
from sb3_tap.common.policies import PlanningPolicy, gamma_fixed_after_training
from sb3_tap.common.precision import bfloat16_enabled
from sb3_tap.common.settings import RemovedSettings, check_seed, is_integer
from sb3_tap.common.transformer import TransformerConfig, configure_adamw, pack_linears_for_cpu_inference
from sb3_tap.data import NormalizationStats, TokenLayout
from sb3_tap.tap.critic import NO_CRITIC, bootstrap_value, build_critic
from sb3_tap.tap.planning import LatentPlanner, Plan, PlannerConfig
from sb3_tap.tap.prior import LatentPrior
from sb3_tap.tap.vqvae import TrajectoryVQVAE

#: SB3's ``state`` of a TAP policy with ``replan_every > 1``: the actions of every env's plan (n_envs, H, A), how many
#: of them each env has executed (n_envs,), and the version of the planning settings they were planned under (1,).
PlanState = tuple[np.ndarray, np.ndarray, np.ndarray]


def check_replan_every(replan_every: Any, horizon: int) -> None:
    """Raise a ValueError naming expected and given unless ``replan_every`` is an integer in [1, horizon]."""
    if not is_integer(replan_every) or not 1 <= replan_every <= horizon:
        raise ValueError(f"replan_every must be an integer in [1, horizon={horizon}], got {replan_every!r}")


def check_tap_planning(
    config: Any, extras: Mapping[str, Any], latent_step: int, sequence_length: int, has_critic: bool
) -> None:
    """Raise a ValueError naming expected and given for planning settings a TAP model of these sizes cannot plan with:
    the settings' own checks, ``bootstrap="critic"`` without a value critic, ``replan_every`` outside [1, H] and a
    planning seed torch's generators refuse. Checked on construction (before any network is built) and by
    ``set_planning``.

    :param config: the planner's settings
    :param extras: ``replan_every`` and ``planning_seed``
    :param latent_step: steps per code L
    :param sequence_length: the training window T
    :param has_critic: whether the model has a value critic
    """
    if not isinstance(config, PlannerConfig):
        raise ValueError(f"expected PlannerConfig planning settings, got {type(config).__name__}")
    config.validate(latent_step, sequence_length)
    if config.bootstrap == "critic" and not has_critic:
        raise ValueError(NO_CRITIC)
    check_replan_every(extras["replan_every"], config.horizon)
    check_seed("planning_seed", extras["planning_seed"])


def _planning_from_old_argument(arguments: dict[str, Any]) -> dict[str, Any]:
    """A policy file's constructor arguments of before the planning settings were arguments themselves: the one
    ``planning`` (a :class:`PlannerConfig`, its ``discount`` read as ``gamma``) spread into its fields (a converter of
    ``TAPPolicy.removed_settings``)."""
    converted = {name: value for name, value in arguments.items() if name != "planning"}
    planning = arguments["planning"]
    if planning is not None:
        converted.update(dataclasses.asdict(planning))
    return converted


class TAPPolicy(PlanningPolicy):
    """Networks of the Trajectory Autoencoding Planner; ``predict`` plans in the latent space.

    Defaults are the paper's locomotion configuration. The planning settings (``horizon`` to ``planning_seed``) are
    given in TAP's ``policy_kwargs`` (``TAP("MlpPolicy", dataset, policy_kwargs=dict(horizon=9, beam_width=16))``) and
    changed after training by ``set_planning``; TAP hands the policy ``latent_step``, ``sequence_length``, ``gamma``,
    ``mixed_precision`` and the value critic's settings itself.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule (initial value used by AdamW)
    :param n_layer: transformer layers (encoder, decoder and prior each)
    :param n_head: attention heads
    :param n_embd: transformer width
    :param dropout: dropout probability
    :param n_codes: codebook size K
    :param code_dim: code width
    :param latent_step: steps per code L
    :param sequence_length: training window T (a multiple of L)
    :param ema_decay: codebook EMA decay
    :param restart_dead_codes: re-initialise unused codes during training (off in the paper)
    :param prior_n_layer: layers of the prior (default: ``n_layer``)
    :param prior_n_embd: width of the prior (default: ``n_embd``)
    :param weight_decay: AdamW weight decay on linear weights
    :param betas: AdamW betas
    :param gamma: the discount of the planning objective: the one the values were trained with (TAP's ``gamma``)
    :param horizon: planning horizon H in steps (a multiple of L, at most T)
    :param beam_width: beam width B
    :param expansion: expansion factor E
    :param ood_weight: alpha of the OOD penalty
    :param prob_threshold: beta of the OOD penalty
    :param planner: "beam", "prior" (direct sampling) or "uniform"; see :data:`sb3_tap.tap.planning.PLANNERS`
    :param n_samples: sequences of the sampling planners
    :param use_cache: key/value caches during planning
    :param ood_threshold: where the OOD penalty starts: "cumulative" (n ln beta after n codes) or "horizon" (the
        reference implementation's (H / L) ln beta at every step); see :data:`sb3_tap.tap.planning.OOD_THRESHOLDS`
    :param deduplicate: compute repeated candidates once (the same search; see :class:`PlannerConfig`)
    :param bootstrap: the value after a candidate's decoded steps: "decoded" (the decoder's value column, the paper's)
        or "critic" (the value critic at the last decoded state; needs ``value_critic``; no profile uses it); see
        :data:`sb3_tap.tap.planning.BOOTSTRAPS`
    :param replan_every: execute this many actions of a plan before planning again (1: replan every step); the plans
        being executed travel in the ``state`` that ``predict`` returns (pass it back, as ``evaluate_policy`` does)
    :param planning_seed: seed of the planner's draws under ``deterministic=True``
    :param mixed_precision: plan with bfloat16 copies of the networks (where the device has native bfloat16)
    :param value_critic: also hold an :class:`~sb3_tap.common.expectile.ExpectileCritic` (V(s) by expectile
        regression on the dataset's transitions, for ``bootstrap="critic"``: :mod:`sb3_tap.tap.critic`)
    :param critic_net_arch: hidden sizes of the critic's Q and V networks (IQL's 256 x 256 by default)
    :param critic_learning_rate: Adam learning rate of the critic's Q and V networks
    """

    planning_config_class: ClassVar[type] = PlannerConfig
    planning_extras: ClassVar[tuple[str, ...]] = ("replan_every", "planning_seed")
    fixed_after_training = gamma_fixed_after_training("TAP's value targets")
    #: policy files saved before the planning settings were constructor arguments held them in one ``planning``
    removed_settings: ClassVar[RemovedSettings] = RemovedSettings(converters={"planning": _planning_from_old_argument})
    planning: PlannerConfig
    token_mean: torch.Tensor  # buffers
    token_std: torch.Tensor
    # set with the critic by build_critic (sb3_tap.tap.critic); absent on a policy without one
    critic_q_optimizer: torch.optim.Optimizer
    critic_v_optimizer: torch.optim.Optimizer

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_layer: int = 4,
        n_head: int = 4,
        n_embd: int = 512,
        dropout: float = 0.1,
        n_codes: int = 512,
        code_dim: int = 512,
        latent_step: int = 3,
        sequence_length: int = 24,
        ema_decay: float = 0.99,
        restart_dead_codes: bool = False,
        prior_n_layer: int | None = None,
        prior_n_embd: int | None = None,
        weight_decay: float = 0.1,
        betas: tuple[float, float] = (0.9, 0.95),
        gamma: float = 0.99,
        horizon: int = 15,
        beam_width: int = 64,
        expansion: int = 4,
        ood_weight: float = 500.0,
        prob_threshold: float = 0.05,
        planner: str = "beam",
        n_samples: int = 2048,
        use_cache: bool = True,
        ood_threshold: str = "cumulative",
        deduplicate: bool = True,
        bootstrap: str = "decoded",
        replan_every: int = 1,
        planning_seed: int = 0,
        mixed_precision: bool = False,
        value_critic: bool = False,
        critic_net_arch: list[int] | None = None,
        critic_learning_rate: float = 3e-4,
    ) -> None:
        planning = PlannerConfig(
            horizon=horizon,
            beam_width=beam_width,
            expansion=expansion,
            gamma=gamma,
            ood_weight=ood_weight,
            prob_threshold=prob_threshold,
            planner=planner,
            n_samples=n_samples,
            use_cache=use_cache,
            ood_threshold=ood_threshold,
            deduplicate=deduplicate,
            bootstrap=bootstrap,
        )
        extras = {"replan_every": replan_every, "planning_seed": planning_seed}
        # before any network is built (the model's own sizes are the arguments'): the checks of set_planning
        check_tap_planning(planning, extras, latent_step, sequence_length, has_critic=bool(value_critic))
        super().__init__(observation_space, action_space, planning, **extras)
        self.architecture = dict(
            n_layer=n_layer,
            n_head=n_head,
            n_embd=n_embd,
            dropout=dropout,
            n_codes=n_codes,
            code_dim=code_dim,
            latent_step=latent_step,
            sequence_length=sequence_length,
            ema_decay=ema_decay,
            restart_dead_codes=restart_dead_codes,
            prior_n_layer=prior_n_layer,
            prior_n_embd=prior_n_embd,
            weight_decay=weight_decay,
            betas=betas,
        )
        self.mixed_precision = mixed_precision
        transformer = TransformerConfig(n_layer, n_head, n_embd, sequence_length, dropout)
        self.vqvae = TrajectoryVQVAE(
            self.obs_dim,
            self.action_dim,
            sequence_length,
            latent_step,
            n_codes,
            code_dim,
            transformer,
            ema_decay=ema_decay,
            restart_dead_codes=restart_dead_codes,
        )
        n_layer_prior, n_embd_prior = prior_n_layer or n_layer, prior_n_embd or n_embd
        prior_transformer = TransformerConfig(n_layer_prior, n_head, n_embd_prior, sequence_length, dropout)
        self.prior = LatentPrior(self.obs_dim, n_codes, sequence_length // latent_step, prior_transformer).to(self.device)
        self.prior_optimizer = configure_adamw(self.prior, lr_schedule(1), weight_decay, betas)
        token_dim = self.vqvae.token_dim
        # mean/std of every token column; the flag column stays (0, 1) so decoded probabilities pass through
        self.register_buffer("token_mean", torch.zeros(token_dim))
        self.register_buffer("token_std", torch.ones(token_dim))
        self.optimizer = configure_adamw(self.vqvae, lr_schedule(1), weight_decay, betas)
        if critic_net_arch is not None and (
            not isinstance(critic_net_arch, list | tuple) or not all(is_integer(n) and n >= 1 for n in critic_net_arch)
        ):
            raise ValueError(f"critic_net_arch must be a list of positive layer sizes, got {critic_net_arch!r}")
        self.value_critic, self.critic_learning_rate = False, critic_learning_rate
        self.critic_net_arch = [int(n) for n in critic_net_arch] if critic_net_arch is not None else [256, 256]
        self.critic: ExpectileCritic | None = None
        if value_critic:  # built last: the VQ-VAE and the prior get the same initial weights with or without it
            build_critic(self, self.critic_net_arch)
        self._random_generators: torch.Generator | None = None
        self._bf16_modules: tuple[TrajectoryVQVAE, LatentPrior] | None = None
        self._planning_version = 0  # counts set_planning calls: a state planned under older settings is not continued
        self.last_plan: Plan | None = None
        self.last_planning_time = 0.0

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        # the planner's settings are named like the constructor's arguments (gamma included)
        data.update(
            self.architecture,
            **dataclasses.asdict(self.planning),
            **self.planning_state.extras,
            mixed_precision=self.mixed_precision,
            value_critic=self.value_critic,
            critic_net_arch=self.critic_net_arch,
            critic_learning_rate=self.critic_learning_rate,
        )
        return data

    @property
    def replan_every(self) -> int:
        """Actions of a plan each env executes before it plans again."""
        return self.planning_state.extras["replan_every"]

    def planning_changed(self) -> None:
        self._planning_version += 1

    def check_planning(self, config: Any, extras: Mapping[str, Any]) -> None:
        """:func:`check_tap_planning` with the model's latent step, window and critic."""
        check_tap_planning(config, extras, self.vqvae.latent_step, self.vqvae.sequence_length, self.critic is not None)

    @property
    def layout(self) -> TokenLayout:
        """The columns of the VQ-VAE's step tokens (and of ``token_mean`` / ``token_std``)."""
        return self.vqvae.layout

    # -- normalisation ------------------------------------------------------------------------------------------------

    def set_normalization(self, stats: NormalizationStats) -> None:
        """Store the dataset statistics; a saved policy then normalises raw observations on its own."""
        layout = self.layout
        mean = layout.join(stats.obs_mean, stats.action_mean, stats.reward_mean, stats.value_mean, flag=0.0)
        std = layout.join(stats.obs_std, stats.action_std, stats.reward_std, stats.value_std, flag=1.0)
        self.token_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.token_std.copy_(torch.as_tensor(std, dtype=torch.float32))
        self.set_observation_normalization(stats.obs_mean, stats.obs_std)

    def normalization(self) -> NormalizationStats:
        """The stored statistics as a :class:`~sb3_tap.data.NormalizationStats`."""
        mean, std = self.token_mean.cpu().numpy(), self.token_std.cpu().numpy()
        layout = self.layout
        observation, action, reward, value = layout.observation, layout.action, layout.reward_column, layout.value_column
        return NormalizationStats(
            mean[observation], std[observation], mean[action], std[action], mean[reward], std[reward], mean[value], std[value]
        )

    # -- planning -----------------------------------------------------------------------------------------------------

    def make_planner(self) -> LatentPlanner:
        """A planner over the current weights (bfloat16 copies of them under ``mixed_precision``, where the device has
        native bfloat16)."""
        vqvae, prior = self.vqvae, self.prior
        if bfloat16_enabled(self.mixed_precision, self.device):
            # Casting once per weight update, not inside every matmul of every plan as autocast does (measured: the
            # casts were a fifth of the planning time); training invalidates the copies. Their linears' weights are
            # also packed once for oneDNN (see PackedLinear).
            if self._bf16_modules is None:
                self._bf16_modules = (
                    pack_linears_for_cpu_inference(copy.deepcopy(self.vqvae).to(torch.bfloat16).eval()),
                    pack_linears_for_cpu_inference(copy.deepcopy(self.prior).to(torch.bfloat16).eval()),
                )
            vqvae, prior = self._bf16_modules
        state_value = bootstrap_value(self.planning, self.critic)
        return LatentPlanner(vqvae, prior, self.token_mean, self.token_std, self.planning, state_value=state_value)

    def set_training_mode(self, mode: bool) -> None:
        if mode:
            self._bf16_modules = None
        super().set_training_mode(mode)

    def load_state_dict(self, *args: Any, **kwargs: Any) -> Any:
        self._bf16_modules = None
        return super().load_state_dict(*args, **kwargs)

    def reseed(self, seed: int) -> None:
        """Restart the stochastic planning stream from ``seed`` (``TAP.set_random_seed``): the same seed, the same plans.

        :param seed: the seed
        """
        self._random_generators = torch.Generator().manual_seed(int(seed))

    def _generators(self, n: int, deterministic: bool) -> list[torch.Generator]:
        """One generator per observation: each seeded by ``planning_seed`` under ``deterministic``, else drawn from the
        stochastic stream (:meth:`reseed`)."""
        if deterministic:
            seeds = [self.planning_seed] * n
        else:
            if self._random_generators is None:
                # seeded from torch's global generator, which the algorithm's ``seed`` sets (SB3's set_random_seed)
                self._random_generators = torch.Generator().manual_seed(int(torch.randint(2**62, (1,))))
            seeds = torch.randint(2**62, (n,), generator=self._random_generators).tolist()
        return [torch.Generator(device=self.device).manual_seed(int(seed)) for seed in seeds]

    def plan(self, observation: torch.Tensor, deterministic: bool = True, record: bool = False) -> Plan:
        """Plan for raw observations (N, S); returns the best plan of each (de-normalised).

        :param observation: raw observations (N, S)
        :param deterministic: plan with the deterministic stream (``planning_seed``)
        :param record: also keep what the search saw (``Plan.record``, for :mod:`sb3_tap.tap.diagnostics`); the same
            plans either way
        """
        if self.training or self.vqvae.training or self.prior.training:
            self.set_training_mode(False)  # walks every module: ~1 ms, worth skipping when already in eval mode
        start = time.perf_counter()
        normalized = self.normalize_observation(observation.float())
        with torch.inference_mode():
            generators = self._generators(len(observation), deterministic)
            plan = self.make_planner().plan(normalized, generators, record=record)
        self.last_plan, self.last_planning_time = plan, time.perf_counter() - start
        return plan

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Plan for one observation or a batch (one per env) and return the action(s) to execute and the next state.

        How ``state`` flows (as in sb3-contrib's recurrent policies): with ``replan_every = k > 1`` the returned state
        (:data:`PlanState`) holds every env's plan being executed. Pass it back with the next observations, as SB3's
        ``evaluate_policy`` and ``EvalCallback`` do, and each env executes k actions of its plan before it plans again;
        an env whose episode starts (``episode_start``) plans at once, the others go on with their plans, so a VecEnv's
        envs act as each would alone. ``state=None`` (a first call, or a caller that does not pass the state back)
        plans for every env; so does a state made for another number of envs or under other planning settings (after
        ``set_planning``). With ``replan_every = 1`` every call plans and ``state`` comes back as given. The policy
        keeps no per-env plans itself: ``model.predict`` and ``model.policy.predict`` act alike.

        :param observation: one observation (S,) or a batch (n_envs, S)
        :param state: the state the previous call returned (or None)
        :param episode_start: one flag per observation: the env's episode starts (its plan restarts)
        :param deterministic: plan with the deterministic stream (``planning_seed``)
        :return: the action(s) and the state to pass to the next call
        """
        if self.replan_every == 1:
            return super().predict(observation, state, episode_start, deterministic)
        return self._predict_from_plans(observation, state, episode_start, deterministic)

    def _predict_from_plans(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None,
        episode_start: np.ndarray | None,
        deterministic: bool,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """``predict`` with ``replan_every > 1``: the next action of every env's plan, planning for the envs that are due."""
        obs = self.check_observation(observation)
        if obs.ndim == 2 and len(obs) == 0:  # an empty batch: no actions, and the plans of the envs are kept
            return np.zeros((0, self.action_dim), dtype=self.action_space.dtype), state
        batch = obs[None] if obs.ndim == 1 else obs
        actions, executed = self._continued_plans(state, len(batch))
        due = executed >= self.replan_every
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if len(starts) != len(batch):
                raise ValueError(f"expected one episode_start flag per observation ({len(batch)}), got {len(starts)}")
            due |= starts
        rows = np.flatnonzero(due)
        if len(rows):
            actions[rows] = self._planned_actions(batch, rows, deterministic)
            executed[rows] = 0
        action = np.clip(actions[np.arange(len(batch)), executed], self.action_space.low, self.action_space.high)
        next_state = (actions, executed + 1, np.array([self._planning_version]))
        return (action[0] if obs.ndim == 1 else action), next_state

    def _continued_plans(self, state: tuple[np.ndarray, ...] | None, n_envs: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the plans of ``state`` and their executed counts; every env due to plan when ``state`` is None, is
        for another number of envs, or was planned under other settings."""
        horizon = self.planning.horizon
        if state is not None and len(state) == 3:
            actions, executed, version = (np.asarray(part) for part in state)
            if actions.shape == (n_envs, horizon, self.action_dim) and version.tolist() == [self._planning_version]:
                return actions.astype(np.float32, copy=True), executed.astype(np.int64, copy=True).reshape(n_envs)
        return np.zeros((n_envs, horizon, self.action_dim), dtype=np.float32), np.full(n_envs, self.replan_every)

    def _planned_actions(self, batch: np.ndarray, rows: np.ndarray, deterministic: bool) -> np.ndarray:
        """The actions (len(rows), H, A) of new plans for the observations ``batch[rows]`` (envs ``rows``)."""
        plan = self.plan(torch.as_tensor(batch[rows], device=self.device), deterministic)
        planned = plan.trajectory[:, :, self.layout.action].float().cpu().numpy()
        # checked before the caller keeps anything: the envs of a refused plan plan again at their next decision
        self.check_actions(planned[:, : self.replan_every], batch[rows])
        return planned

    # a tensor, never SB3's dict of tensors: OfflinePolicy refuses all observation spaces but flat Boxes
    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:  # type: ignore[override]
        plan = self.plan(observation, deterministic)
        return plan.trajectory[:, 0, self.layout.action]
