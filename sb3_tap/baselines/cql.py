"""Conservative Q-Learning, CQL(H) (Kumar, Zhou, Tucker & Levine, NeurIPS 2020), in the package's offline API.

A SAC agent (tanh-Gaussian actor, twin critics with Polyak targets, automatic entropy tuning towards ``-|A|``) whose
critic loss adds the conservative penalty

    alpha * ( log sum_a exp Q(s, a)  -  Q(s, a_data) )

that pushes Q down on out-of-distribution actions and up on dataset actions. The log-sum-exp is estimated as in the
reference CQL(H) implementation with ``n_actions`` (10) actions from each of: the uniform distribution on [-1, 1]^|A|,
the current policy at s and the current policy at s' (all evaluated at s), importance-corrected by subtracting each
proposal's log-density. With ``lagrange=True`` the weight alpha' is learned so that the gap stays near
``target_action_gap`` (the CQL paper's Lagrangian variant).

Defaults are the paper's Gym-MuJoCo settings: alpha 10, actor lr 1e-4, critic lr 3e-4, discount 0.99, tau 0.005, no
entropy term in the TD backup (``backup_entropy=False``, the reference's "deterministic backup"), 256x256 networks
(CORL uses three hidden layers for the critics: ``policy_kwargs=dict(net_arch=dict(pi=[256, 256],
qf=[256, 256, 256]))``). The reference starts with ``policy_bc_steps`` (40k of 1M) of behaviour cloning for the actor;
it is 0 here by default.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, cast

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import polyak_update
from torch import nn

from sb3_tap.common.mlp import GaussianActor, QNetworks, freeze, set_learning_rate, split_net_arch
from sb3_tap.common.policies import OfflinePolicy
from sb3_tap.common.transition_algorithm import TransitionOfflineAlgorithm
from sb3_tap.common.updates import gradient_step


class CQLPolicy(OfflinePolicy):
    """Tanh-Gaussian actor, twin critic (+ target), entropy coefficient and Lagrange multiplier of CQL.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param lr_schedule: critic learning-rate schedule (its initial value sets Adam's; also used for alpha')
    :param actor_learning_rate: actor (and entropy coefficient) learning rate
    :param net_arch: hidden sizes, a list for both networks or ``dict(pi=..., qf=...)``
    :param activation_fn: hidden activation
    :param n_critics: number of critics
    :param initial_ent_coef: initial entropy coefficient
    :param initial_alpha_prime: initial Lagrange multiplier (``lagrange=True`` only)
    :param log_std_bounds: clamp range of the actor's state-dependent log-std
    """

    constructor_attributes: ClassVar[tuple[str, ...]] = (
        "actor_learning_rate",
        "net_arch",
        "activation_fn",
        "n_critics",
        "initial_ent_coef",
        "initial_alpha_prime",
        "log_std_bounds",
    )

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        actor_learning_rate: float = 1e-4,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        n_critics: int = 2,
        initial_ent_coef: float = 1.0,
        initial_alpha_prime: float = 1.0,
        log_std_bounds: tuple[float, float] = (-20.0, 2.0),
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=True)
        self.actor_learning_rate = actor_learning_rate
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.n_critics = n_critics
        self.initial_ent_coef = initial_ent_coef
        self.initial_alpha_prime = initial_alpha_prime
        self.log_std_bounds = log_std_bounds
        arch = split_net_arch(net_arch, ("pi", "qf"))
        self.actor = GaussianActor(
            self.obs_dim, self.action_dim, arch["pi"], activation_fn, squash="distribution", log_std_bounds=log_std_bounds
        )
        self.critic = QNetworks(self.obs_dim, self.action_dim, arch["qf"], activation_fn, n_critics)
        self.critic_target = freeze(QNetworks(self.obs_dim, self.action_dim, arch["qf"], activation_fn, n_critics))
        self.critic_target.load_state_dict(self.critic.state_dict())
        # Parameters of the policy module, so that save/load and .to(device) carry them with the networks.
        self.log_ent_coef = nn.Parameter(torch.tensor(math.log(initial_ent_coef)))
        self.log_alpha_prime = nn.Parameter(torch.tensor(math.log(initial_alpha_prime)))
        critic_lr = lr_schedule(1)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=actor_learning_rate)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)
        self.ent_coef_optimizer = torch.optim.Adam([self.log_ent_coef], lr=actor_learning_rate)
        self.alpha_prime_optimizer = torch.optim.Adam([self.log_alpha_prime], lr=critic_lr)

    # a tensor, never SB3's dict of tensors: OfflinePolicy refuses all observation spaces but flat Boxes
    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:  # type: ignore[override]
        return self.actor(self.normalize_observation(observation.float()), deterministic=deterministic)


class CQL(TransitionOfflineAlgorithm):
    """Conservative Q-Learning on a Minari dataset (see :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm`).

    :param policy: ``"MlpPolicy"`` or a :class:`CQLPolicy` subclass
    :param dataset: Minari id, list of ids or ``MinariDataset``
    :param learning_rate: critic learning rate (constant or schedule)
    :param actor_learning_rate: actor and entropy-coefficient learning rate
    :param batch_size: minibatch size
    :param gamma: discount factor
    :param tau: Polyak coefficient of the target critics
    :param ent_coef: ``"auto"`` (learned towards ``target_entropy``) or a fixed entropy coefficient
    :param target_entropy: ``"auto"`` (``-|A|``) or a number
    :param backup_entropy: subtract ``alpha * log pi(a' | s')`` in the TD target (SAC); off in the reference CQL
    :param min_q_weight: weight alpha of the conservative penalty
    :param n_actions: actions sampled per state from each of the three proposals
    :param temperature: temperature of the log-sum-exp
    :param importance_sampling: subtract the proposals' log-densities (CQL(H) of the reference); False: plain
        log-sum-exp over the sampled Q-values and Q(s, a_data)
    :param lagrange: learn the penalty weight alpha' by dual gradient descent on ``gap - target_action_gap``
    :param target_action_gap: the gap threshold of the Lagrangian variant
    :param policy_bc_steps: first updates whose actor loss is behaviour cloning (``alpha log pi - log pi(a_data)``)
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CQLPolicy}
    #: set by _make_policy from the algorithm's settings (policy_kwargs may override them)
    policy_arguments: ClassVar[tuple[str, ...]] = ("actor_learning_rate", "initial_ent_coef")
    policy: CQLPolicy
    policy_class: type[CQLPolicy]

    def __init__(
        self,
        policy: str | type[CQLPolicy] = "MlpPolicy",
        dataset: Any = None,
        learning_rate: float | Schedule = 3e-4,
        actor_learning_rate: float = 1e-4,
        batch_size: int = 256,
        gamma: float = 0.99,
        tau: float = 0.005,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        backup_entropy: bool = False,
        min_q_weight: float = 10.0,
        n_actions: int = 10,
        temperature: float = 1.0,
        importance_sampling: bool = True,
        lagrange: bool = False,
        target_action_gap: float = 10.0,
        policy_bc_steps: int = 0,
        **kwargs: Any,
    ) -> None:
        if not (ent_coef == "auto" or (isinstance(ent_coef, (int, float)) and ent_coef > 0)):
            raise ValueError(f"ent_coef must be 'auto' or a positive number, got {ent_coef!r}")
        if n_actions < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        self.actor_learning_rate = actor_learning_rate
        self.gamma = gamma
        self.tau = tau
        self.ent_coef = ent_coef
        self.target_entropy = target_entropy
        self.backup_entropy = backup_entropy
        self.min_q_weight = min_q_weight
        self.n_actions = n_actions
        self.temperature = temperature
        self.importance_sampling = importance_sampling
        self.lagrange = lagrange
        self.target_action_gap = target_action_gap
        self.policy_bc_steps = policy_bc_steps
        super().__init__(policy, dataset, learning_rate=learning_rate, batch_size=batch_size, **kwargs)

    def _make_policy(self) -> CQLPolicy:
        kwargs: dict[str, Any] = {"actor_learning_rate": self.actor_learning_rate}
        if self.ent_coef != "auto":
            kwargs["initial_ent_coef"] = float(self.ent_coef)
        kwargs.update(self.policy_kwargs)  # explicit policy_kwargs win
        return self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        action_dim = int(cast(spaces.Box, self.action_space).shape[0])  # a Box: super()._setup_model refuses others
        self._target_entropy = -float(action_dim) if self.target_entropy == "auto" else float(self.target_entropy)

    def _conservative_logsumexp(
        self, q_sampled: torch.Tensor, q_data: torch.Tensor, log_densities: torch.Tensor
    ) -> torch.Tensor:
        """``temperature * logsumexp(Q / temperature)`` over the sampled actions, per critic and state: ``(C, B)``.

        :param q_sampled: ``(C, B, 3 * n_actions)`` critic values of the uniform, pi(s) and pi(s') samples
        :param q_data: ``(C, B)`` critic values of the dataset actions
        :param log_densities: ``(B, 3 * n_actions)`` log-density of each sample under its proposal
        """
        if self.importance_sampling:
            # log E_{a~mu}[exp Q(s,a) / mu(a)] estimated from the samples: the 1/n and 1/3 constants are dropped, as in
            # the reference (they shift the penalty by a constant and do not change its gradient).
            scores = q_sampled - log_densities
        else:
            scores = torch.cat([q_sampled, q_data.unsqueeze(-1)], dim=-1)
        return self.temperature * torch.logsumexp(scores / self.temperature, dim=-1)

    def _update_ent_coef(self, log_pi: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor | float]]:
        """SAC's automatic entropy tuning towards ``target_entropy`` (when ``ent_coef="auto"``); returns the coefficient
        to use in this update and the metrics.

        :param log_pi: log-probabilities of the current policy's actions at s
        """
        policy = self.policy
        metrics: dict[str, torch.Tensor | float] = {}
        if self.ent_coef == "auto":
            ent_coef_loss = -(policy.log_ent_coef * (log_pi.detach() + self._target_entropy)).mean()
            gradient_step(policy.ent_coef_optimizer, ent_coef_loss)
            metrics["train/ent_coef_loss"] = ent_coef_loss.detach()
        return policy.log_ent_coef.detach().exp(), metrics

    def _td_target(self, batch: dict[str, torch.Tensor], ent_coef: torch.Tensor) -> torch.Tensor:
        """``r + gamma (1 - done) min Q_target(s', a')`` with ``a' ~ pi(s')`` (minus the entropy term with
        ``backup_entropy``); no gradient.

        :param batch: the minibatch
        :param ent_coef: the entropy coefficient of this update
        """
        next_obs = batch["next_observations"]
        with torch.no_grad(), self.autocast():
            next_actions, next_log_pi = self.policy.actor.action_log_prob(next_obs)
            next_q = self.policy.critic_target.min_q(next_obs, next_actions)
            if self.backup_entropy:
                next_q = next_q - ent_coef * next_log_pi
            return batch["rewards"] + self.gamma * (1.0 - batch["terminations"]) * next_q

    def _penalty_actions(self, obs: torch.Tensor, next_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The ``3 n_actions`` actions per state of the log-sum-exp estimate (uniform, pi(s), pi(s')) and each one's
        log-density under its proposal: ``(B, 3 n, |A|)`` and ``(B, 3 n)``; no gradient into the actor.

        :param obs: normalised observations s
        :param next_obs: normalised next observations s'
        """
        batch_size, action_dim, n = obs.shape[0], self.policy.action_dim, self.n_actions
        actor = self.policy.actor
        with torch.no_grad(), self.autocast():
            random_actions = torch.rand(batch_size, n, action_dim, device=obs.device) * 2.0 - 1.0
            current_actions, current_log_pi = actor.action_log_prob(obs.unsqueeze(1).expand(-1, n, -1))
            next_state_actions, next_state_log_pi = actor.action_log_prob(next_obs.unsqueeze(1).expand(-1, n, -1))
            uniform_log_density = torch.full((batch_size, n), action_dim * math.log(0.5), device=obs.device)
            log_densities = torch.cat([uniform_log_density, current_log_pi, next_state_log_pi], dim=1)
        return torch.cat([random_actions, current_actions, next_state_actions], dim=1), log_densities

    def _update_alpha_prime(self, penalty: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor | float]]:
        """The Lagrangian variant's dual step on alpha' (``lagrange=True``): alpha' grows while the weighted gap is
        above ``target_action_gap``; returns the penalty to add to the critic loss and the metrics.

        :param penalty: ``min_q_weight * gap`` per critic
        """
        alpha_prime = self.policy.log_alpha_prime.exp().clamp(0.0, 1e6)
        alpha_prime_loss = -(alpha_prime * (penalty.detach() - self.target_action_gap)).mean()
        gradient_step(self.policy.alpha_prime_optimizer, alpha_prime_loss)
        metrics: dict[str, torch.Tensor | float] = {
            "train/alpha_prime": alpha_prime.detach(),
            "train/alpha_prime_loss": alpha_prime_loss.detach(),
        }
        return alpha_prime.detach() * (penalty - self.target_action_gap), metrics

    def _update_critic(self, batch: dict[str, torch.Tensor], ent_coef: torch.Tensor) -> dict[str, torch.Tensor | float]:
        """Critics: the TD loss plus the conservative penalty ``alpha (logsumexp_a Q(s, a) - Q(s, a_data))`` (and the
        Lagrange multiplier's update); returns the metrics.

        :param batch: the minibatch
        :param ent_coef: the entropy coefficient of this update
        """
        obs, n = batch["observations"], self.n_actions
        td_target = self._td_target(batch, ent_coef)
        sampled_actions, log_densities = self._penalty_actions(obs, batch["next_observations"])
        # One critic pass over the dataset action and the 3 n sampled actions, all at s.
        all_actions = torch.cat([batch["actions"].unsqueeze(1), sampled_actions], dim=1)
        with self.autocast():
            q_all = self.policy.critic(obs.unsqueeze(1).expand(-1, 1 + 3 * n, -1), all_actions).float()
        q_data, q_sampled = q_all[:, :, 0], q_all[:, :, 1:]
        td_loss = (q_data - td_target.float()).pow(2).mean(dim=1).sum()
        # Conservative gap per critic: E_s[logsumexp_a Q(s, a)] - E_{(s,a)~D}[Q(s, a)].
        gap = self._conservative_logsumexp(q_sampled, q_data, log_densities).mean(dim=1) - q_data.mean(dim=1)
        penalty = self.min_q_weight * gap
        metrics: dict[str, torch.Tensor | float] = {}
        if self.lagrange:
            penalty, metrics = self._update_alpha_prime(penalty)
        critic_loss = td_loss + penalty.sum()
        gradient_step(self.policy.critic_optimizer, critic_loss)
        return {
            **metrics,
            "train/critic_loss": critic_loss.detach(),
            "train/td_loss": td_loss.detach(),
            "train/cql_penalty": penalty.detach().sum(),
            "train/conservative_gap": gap.detach().mean(),
            "train/q_data_mean": q_data.detach().mean(),
            "train/q_random_mean": q_sampled[:, :, :n].detach().mean(),
            "train/q_policy_mean": q_sampled[:, :, n : 2 * n].detach().mean(),
        }

    def _update_actor(
        self, batch: dict[str, torch.Tensor], pi_actions: torch.Tensor, log_pi: torch.Tensor, ent_coef: torch.Tensor
    ) -> dict[str, torch.Tensor | float]:
        """Actor: SAC's loss against the updated critic (behaviour cloning during the first ``policy_bc_steps``
        updates); returns the metrics.

        :param batch: the minibatch
        :param pi_actions: the current policy's actions at s, drawn before the critic's update (with their graph)
        :param log_pi: their log-probabilities (with their graph)
        :param ent_coef: the entropy coefficient of this update
        """
        policy, obs = self.policy, batch["observations"]
        # The critic's weights need no gradient here; only the path to the actions does.
        policy.critic.requires_grad_(False)
        with self.autocast():
            if self.num_timesteps < self.policy_bc_steps:
                actor_loss = (ent_coef * log_pi - policy.actor.log_prob(obs, batch["actions"])).mean()
            else:
                q_pi = policy.critic.min_q(obs, pi_actions).float()
                actor_loss = (ent_coef * log_pi - q_pi).mean()
        policy.critic.requires_grad_(True)
        gradient_step(policy.actor_optimizer, actor_loss)
        return {
            "train/actor_loss": actor_loss.detach(),
            "train/ent_coef": ent_coef,
            "train/entropy": -log_pi.detach().mean(),
            "train/actor_learning_rate": policy.actor_optimizer.param_groups[0]["lr"],
        }

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        policy = self.policy
        critic_lr = self.lr_schedule(self._current_progress_remaining)
        set_learning_rate(policy.critic_optimizer, critic_lr)
        set_learning_rate(policy.alpha_prime_optimizer, critic_lr)
        # The current policy's actions at s, drawn once: for the entropy coefficient and, after the critic, the actor.
        with self.autocast():
            pi_actions, log_pi = policy.actor.action_log_prob(batch["observations"])
        ent_coef, ent_coef_metrics = self._update_ent_coef(log_pi)
        critic_metrics = self._update_critic(batch, ent_coef)
        actor_metrics = self._update_actor(batch, pi_actions, log_pi, ent_coef)
        polyak_update(policy.critic.parameters(), policy.critic_target.parameters(), self.tau)
        return {"train/learning_rate": critic_lr, **ent_coef_metrics, **critic_metrics, **actor_metrics}
