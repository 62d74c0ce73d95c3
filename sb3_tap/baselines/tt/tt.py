"""The Trajectory Transformer baseline (Janner et al., "Offline Reinforcement Learning as One Big Sequence Modeling
Problem", 2021) as an SB3 offline algorithm.

Training: next-token cross-entropy over windows of ``sequence_length`` discretised transitions, action tokens weighted
``action_weight`` times more. Acting: TT's beam search (:mod:`sb3_tap.baselines.tt.planning`) from the current
observation; the first action of the best plan is executed.

Defaults follow TT's locomotion configuration: width 128 (4 heads of 32), 4 layers, dropout 0.1, 100 quantile bins per
dimension, training windows of 10 transitions, action weight 5, learning rate 6e-4, batch 256, AdamW (betas 0.9/0.95,
weight decay 0.1), gradient clip 1, termination penalty -100 (pass None for datasets without failure terminations);
planning horizon 15, beam width 128, expansion 2 (TT's ``n_expand``), context of 5 transitions, greedy observations and
rewards/values, action cdf filter 0.6, discount ``gamma`` 0.99. (The TAP paper's latency comparison uses beam width 64 and
expansion 4.)

Limitation: TT conditions its plans on up to 4 past transitions with their real rewards (``prefix_context``). SB3's
``predict`` receives no rewards, so ``predict`` plans from the current observation only (TT's
``prefix_context=False``); :meth:`TTPolicy.plan` accepts past transitions as ``context`` for callers that have them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from typing import Any, ClassVar, cast

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_tap.baselines.tt.model import DISCRETIZERS, Discretizer, TrajectoryGPT
from sb3_tap.baselines.tt.planning import BeamPlan, BeamSearchConfig, beam_plan
from sb3_tap.common.offline_algorithm import DatasetLike, OfflineAlgorithm
from sb3_tap.common.policies import PlanningPolicy, gamma_fixed_after_training
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.common.settings import RemovedSettings
from sb3_tap.common.transformer import configure_adamw
from sb3_tap.common.updates import gradient_step
from sb3_tap.data import EpisodeData, TokenLayout, TrajectoryWindows


class TTPolicy(PlanningPolicy):
    """The trajectory GPT, its discretiser (in buffers: a saved model needs no dataset) and the beam-search planner.

    Constructible from the spaces alone (random weights, uniform bins on [-1, 1]) for latency measurements.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule (initial value used by AdamW)
    :param n_embd: transformer width
    :param n_layer: transformer layers
    :param n_head: attention heads
    :param dropout: dropout probability
    :param n_bins: bins per dimension (vocabulary of each token)
    :param discretizer: ``"quantile"`` (TT's default: equal-mass bins) or ``"uniform"`` (equal-width bins over the
        data range), fitted per dimension on the training data
    :param sequence_length: training window in transitions (the model's block is ``sequence_length * D - 1`` tokens)
    :param max_context_transitions: transitions the model sees while planning (``<= sequence_length``)
    :param horizon: planning horizon H in steps
    :param beam_width: beam width B
    :param expansion: expansion factor E
    :param gamma: discount of the values and of the planning score (fixed after training)
    :param temperature: sampling temperature
    :param k_obs: top-k of observation tokens (1: greedy)
    :param cdf_obs: cdf filter of observation tokens
    :param k_act: top-k of action tokens
    :param cdf_act: cdf filter of action tokens
    :param k_reward: top-k of reward and value tokens (1: greedy)
    :param cdf_reward: cdf filter of reward and value tokens
    :param use_cache: plan with the key/value cache (False: full forward per token, as the original code)
    :param planning_seed: seed of the planner's draws under ``deterministic=True``
    :param weight_decay: AdamW weight decay on linear weights
    :param betas: AdamW betas
    """

    planning_config_class: ClassVar[type] = BeamSearchConfig
    # TT's value tokens were discretised returns under this discount
    fixed_after_training = gamma_fixed_after_training("TT's value tokens")
    #: constructor arguments renamed since files were saved (a model file's policy_kwargs, a policy file's arguments)
    removed_settings: ClassVar[RemovedSettings] = RemovedSettings(renamed={"discount": "gamma"})
    planning: BeamSearchConfig
    discretizer: Discretizer

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_embd: int = 128,
        n_layer: int = 4,
        n_head: int = 4,
        dropout: float = 0.1,
        n_bins: int = 100,
        discretizer: str = "quantile",
        sequence_length: int = 10,
        max_context_transitions: int = 5,
        horizon: int = 15,
        beam_width: int = 128,
        expansion: int = 2,
        gamma: float = 0.99,
        temperature: float = 1.0,
        k_obs: int | None = 1,
        cdf_obs: float | None = None,
        k_act: int | None = None,
        cdf_act: float | None = 0.6,
        k_reward: int | None = 1,
        cdf_reward: float | None = None,
        use_cache: bool = True,
        planning_seed: int = 0,
        weight_decay: float = 0.1,
        betas: tuple[float, float] = (0.9, 0.95),
    ) -> None:
        if discretizer not in DISCRETIZERS:
            raise ValueError(f"discretizer must be one of {DISCRETIZERS}, got {discretizer!r}")
        if not 1 <= max_context_transitions <= sequence_length:
            raise ValueError(
                f"max_context_transitions must be in [1, sequence_length={sequence_length}], got {max_context_transitions}"
            )
        planning = BeamSearchConfig(
            horizon=horizon,
            beam_width=beam_width,
            expansion=expansion,
            gamma=gamma,
            max_context_transitions=max_context_transitions,
            temperature=temperature,
            k_obs=k_obs,
            cdf_obs=cdf_obs,
            k_act=k_act,
            cdf_act=cdf_act,
            k_reward=k_reward,
            cdf_reward=cdf_reward,
            use_cache=use_cache,
        )
        super().__init__(observation_space, action_space, planning, planning_seed=planning_seed)
        self.architecture = dict(
            n_embd=n_embd,
            n_layer=n_layer,
            n_head=n_head,
            dropout=dropout,
            n_bins=n_bins,
            discretizer=discretizer,
            sequence_length=sequence_length,
        )
        self.discretizer_method = discretizer
        self.sequence_length = sequence_length
        self.gamma = gamma
        # tuple(): a model file's JSON gives the betas back as a list (cast: tuple() of a pair types as any length)
        self.weight_decay, self.betas = weight_decay, cast(tuple[float, float], tuple(betas))
        transition_dim = TokenLayout(self.obs_dim, self.action_dim, has_flag=False).token_dim
        self.model = TrajectoryGPT(
            self.obs_dim,
            self.action_dim,
            n_bins,
            block_size=sequence_length * transition_dim - 1,
            n_layer=n_layer,
            n_head=n_head,
            n_embd=n_embd,
            dropout=dropout,
        )
        self.planning.validate(transition_dim, self.model.block_size)
        self.discretizer = Discretizer(transition_dim, n_bins)
        self.optimizer = configure_adamw(self.model, lr_schedule(1), weight_decay, self.betas)

    @property
    def transition_dim(self) -> int:
        """Tokens per transition D = S + A + 2."""
        return self.model.transition_dim

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        # The planner settings are named like the constructor arguments.
        data.update(
            **self.architecture,
            **asdict(self.planning),
            planning_seed=self.planning_seed,
            weight_decay=self.weight_decay,
            betas=self.betas,
        )
        return data

    def check_planning(self, config: Any, extras: Mapping[str, Any]) -> None:
        """The settings' own checks, with the model's transition size and block."""
        if not isinstance(config, BeamSearchConfig):
            raise ValueError(f"expected BeamSearchConfig planning settings, got {type(config).__name__}")
        config.validate(self.transition_dim, self.model.block_size)
        super().check_planning(config, extras)

    def fit_discretizer(self, transitions: np.ndarray) -> None:
        """Fit the bins on raw ``(n, D)`` rows ``[s, a, r, V]``."""
        self.discretizer.fit(transitions, self.discretizer_method)

    def encode_observation(self, observation: torch.Tensor) -> torch.Tensor:
        """``(n, S)`` raw observations -> ``(n, S)`` tokens."""
        return self.discretizer.encode(observation.to(self.discretizer.edges.dtype), self.model.layout.observation)

    def decode_action(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(n, A)`` action tokens -> ``(n, A)`` raw actions (bin centres)."""
        return self.discretizer.decode(tokens, self.model.layout.action)

    def plan(
        self,
        observation: torch.Tensor | np.ndarray,
        deterministic: bool = True,
        generator: torch.Generator | None = None,
        context: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, BeamPlan]:
        """Beam-search plans for a batch of observations.

        :param observation: ``(n, S)`` or ``(S,)`` raw observations
        :param deterministic: draw from a generator seeded with ``planning_seed`` (same observation, same plan);
            otherwise from torch's global generator. Ignored when ``generator`` is given.
        :param generator: source of the planner's draws
        :param context: ``(n, k * D)`` tokens of up to ``max_context_transitions - 1`` past transitions (TT's prefix
            context), or None
        :return: ``(n, A)`` raw first actions of the best plans, and the plans (tokens after the prefix, scores)
        """
        observation = torch.as_tensor(observation, device=self.device)
        if observation.dim() == 1:
            observation = observation[None]
        if generator is None and deterministic:
            generator = torch.Generator(device=self.device).manual_seed(self.planning_seed)
        was_training = self.training
        self.set_training_mode(False)
        try:
            with torch.inference_mode():
                prefix = self.encode_observation(observation)
                if context is not None:
                    prefix = torch.cat([context.to(prefix), prefix], dim=1)
                result = beam_plan(self.model, self.discretizer, prefix, self.planning, generator)
                actions = self.decode_action(result.tokens[:, : self.action_dim])
        finally:
            self.set_training_mode(was_training)
        return actions, result

    # a tensor, never SB3's dict of tensors: OfflinePolicy refuses all observation spaces but flat Boxes
    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:  # type: ignore[override]
        actions, _ = self.plan(observation, deterministic)
        return actions.float()


class TT(OfflineAlgorithm):
    """Trajectory Transformer on a Minari dataset (see :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm`).

    Model and planner sizes go in ``policy_kwargs`` (see :class:`TTPolicy`: ``n_embd``, ``n_layer``, ``n_head``,
    ``n_bins``, ``sequence_length``, ``max_context_transitions``, ``horizon``, ``beam_width``, ``expansion``, ``gamma``,
    ...).
    After training, :meth:`set_planning` changes the planning settings (``TT.load(path, beam_width=32)`` too).

    :param policy: ``"MlpPolicy"`` or a :class:`TTPolicy` subclass
    :param dataset: Minari id, list of ids (concatenated) or ``MinariDataset``
    :param env: optional evaluation env (its spaces must match the dataset's)
    :param learning_rate: AdamW learning rate (constant or schedule)
    :param batch_size: minibatch size in windows
    :param termination_penalty: reward added at true terminations (None, the default of every algorithm here: none;
        the reference's locomotion value, -100, is set by zoo_configs/tt.yml)
    :param action_weight: loss weight of action tokens
    :param reward_weight: loss weight of reward tokens
    :param value_weight: loss weight of value tokens
    :param max_grad_norm: gradient-norm clip
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": TTPolicy}
    planning_settings: ClassVar[tuple[str, ...]] = TTPolicy.planning_setting_names()
    policy: TTPolicy

    def __init__(
        self,
        policy: str | type[TTPolicy] = "MlpPolicy",
        dataset: DatasetLike | None = None,
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 6e-4,
        batch_size: int = 256,
        termination_penalty: float | None = None,
        action_weight: float = 5.0,
        reward_weight: float = 1.0,
        value_weight: float = 1.0,
        max_grad_norm: float = 1.0,
        **kwargs: Any,
    ) -> None:
        self.termination_penalty = termination_penalty
        self.action_weight, self.reward_weight, self.value_weight = action_weight, reward_weight, value_weight
        self.max_grad_norm = max_grad_norm
        super().__init__(policy, dataset, env, learning_rate=learning_rate, batch_size=batch_size, **kwargs)

    def _make_policy(self) -> TTPolicy:
        renamed = [name for name in self.policy_kwargs if name in TTPolicy.removed_settings.renamed]
        if renamed:
            raise ValueError(
                f"policy_kwargs: {renamed[0]} was renamed {TTPolicy.removed_settings.renamed[renamed[0]]}: expected "
                f"policy_kwargs=dict({TTPolicy.removed_settings.renamed[renamed[0]]}=...), got {renamed[0]}"
            )
        return super()._make_policy()  # type: ignore[return-value]

    @property
    def gamma(self) -> float:
        """The discount of the values and of the planning score (the policy's: ``policy_kwargs=dict(gamma=...)``)."""
        return self.policy.gamma

    def _dimension_weights(self) -> torch.Tensor:
        layout = self.policy.model.layout
        weights = torch.ones(layout.token_dim, device=self.device)
        weights[layout.action] = self.action_weight
        weights[layout.reward_column] = self.reward_weight
        weights[layout.value_column] = self.value_weight
        return weights

    def _make_sampler(self, episodes: EpisodeData) -> ArraySampler:
        # TT's windows are TAP's with one step per "latent": the same values, termination penalty and end padding.
        windows = TrajectoryWindows(episodes, self.policy.sequence_length, 1, self.policy.gamma, self.termination_penalty)
        stats, slices = windows.stats, windows.layout.slices()
        tokens = windows.tokens
        # The bins live in raw units, so a loaded policy encodes raw observations with no normalisation statistics.
        raw = np.concatenate(
            [
                stats.unnormalize_observation(tokens[:, slices["observation"]]),
                stats.unnormalize_action(tokens[:, slices["action"]]),
                stats.unnormalize_reward(tokens[:, slices["reward"]]),
                stats.unnormalize_value(tokens[:, slices["value"]]),
            ],
            axis=1,
        )
        if not self._normalization_fitted:
            self.policy.fit_discretizer(raw[windows.mask > 0])
        with torch.no_grad():
            discrete = self.policy.discretizer.encode(torch.as_tensor(raw, device=self.device))
        dtype = np.int16 if self.policy.discretizer.n_bins <= np.iinfo(np.int16).max else np.int64
        arrays = {"tokens": discrete.cpu().numpy().astype(dtype), "mask": windows.mask}
        return ArraySampler(arrays, self.device, windows.starts, self.policy.sequence_length)

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        optimizer = self.policy.optimizer
        self._update_learning_rate(optimizer)
        with self.autocast():
            loss = self.policy.model.loss(batch["tokens"], batch["mask"], self._dimension_weights())
        grad_norm = gradient_step(optimizer, loss, clip=self.policy.model, max_grad_norm=self.max_grad_norm)
        return {"train/loss": loss.detach(), "train/grad_norm": grad_norm.detach()}
