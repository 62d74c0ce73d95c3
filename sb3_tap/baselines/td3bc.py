"""TD3+BC (Fujimoto & Gu, NeurIPS 2021), in the package's offline API.

TD3 (twin critics, target policy smoothing, delayed actor and target updates) whose actor loss adds a behaviour-cloning
term and normalises the Q term by its scale:

    actor_loss = -lambda * Q1(s, pi(s)) + (pi(s) - a_data)^2,   lambda = alpha / mean |Q1(s, pi(s))|   (alpha = 2.5)

so the trade-off between exploiting Q and staying near the data does not depend on the reward scale. Observations are
normalised with the dataset's mean and std (the paper's only other change to TD3). Actions live in [-1, 1], so the
target-smoothing noise (0.2, clipped at 0.5) is in units of half the action range, as in the reference for
``max_action = 1``.
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import polyak_update
from torch import nn

from sb3_tap.common.mlp import DeterministicActor, QNetworks, freeze, set_learning_rate, split_net_arch
from sb3_tap.common.policies import OfflinePolicy
from sb3_tap.common.transition_algorithm import TransitionOfflineAlgorithm
from sb3_tap.common.updates import gradient_step


class TD3BCPolicy(OfflinePolicy):
    """Deterministic tanh actor and twin critic, each with a Polyak target and an Adam optimizer.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule (its initial value sets both Adam optimizers)
    :param net_arch: hidden sizes, a list for both networks or ``dict(pi=..., qf=...)``
    :param activation_fn: hidden activation
    :param n_critics: number of critics
    """

    constructor_attributes: ClassVar[tuple[str, ...]] = ("net_arch", "activation_fn", "n_critics")

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        n_critics: int = 2,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=True)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.n_critics = n_critics
        arch = split_net_arch(net_arch, ("pi", "qf"))
        self.actor = DeterministicActor(self.obs_dim, self.action_dim, arch["pi"], activation_fn)
        self.actor_target = freeze(copy.deepcopy(self.actor))
        self.critic = QNetworks(self.obs_dim, self.action_dim, arch["qf"], activation_fn, n_critics)
        self.critic_target = freeze(copy.deepcopy(self.critic))
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=lr_schedule(1))
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=lr_schedule(1))

    # a tensor, never SB3's dict of tensors: OfflinePolicy refuses all observation spaces but flat Boxes
    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:  # type: ignore[override]
        # A deterministic policy: no exploration noise is added offline, whatever ``deterministic`` says.
        return self.actor(self.normalize_observation(observation.float()))


class TD3BC(TransitionOfflineAlgorithm):
    """TD3+BC on a Minari dataset (see :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm`).

    :param policy: ``"MlpPolicy"`` or a :class:`TD3BCPolicy` subclass
    :param dataset: Minari id, list of ids or ``MinariDataset``
    :param learning_rate: actor and critic learning rate (constant or schedule)
    :param batch_size: minibatch size
    :param gamma: discount factor
    :param tau: Polyak coefficient of the targets
    :param alpha: weight of the normalised Q term against the behaviour-cloning term
    :param policy_noise: std of the target-policy smoothing noise (actions in [-1, 1])
    :param noise_clip: the smoothing noise is clipped to +-this
    :param policy_delay: update the actor and the targets every this many critic updates
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": TD3BCPolicy}
    policy: TD3BCPolicy

    def __init__(
        self,
        policy: str | type[TD3BCPolicy] = "MlpPolicy",
        dataset: Any = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 256,
        gamma: float = 0.99,
        tau: float = 0.005,
        alpha: float = 2.5,
        policy_noise: float = 0.2,
        noise_clip: float = 0.5,
        policy_delay: int = 2,
        **kwargs: Any,
    ) -> None:
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {policy_delay}")
        self.gamma = gamma
        self.tau = tau
        self.alpha = alpha
        self.policy_noise = policy_noise
        self.noise_clip = noise_clip
        self.policy_delay = policy_delay
        self._actor_metrics: dict[str, torch.Tensor | float] = {}
        super().__init__(policy, dataset, learning_rate=learning_rate, batch_size=batch_size, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_actor_metrics"]

    def _update_critic(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Critics: TD3's clipped double-Q target with target policy smoothing; returns ``(Q(s, a), loss)``.

        :param batch: the minibatch
        """
        policy = self.policy
        with torch.no_grad(), self.autocast():
            # Target policy smoothing: the target is an average over nearby actions, not the (overfit) argmax.
            noise = (torch.randn_like(batch["actions"]) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
            next_actions = (policy.actor_target(batch["next_observations"]) + noise).clamp(-1.0, 1.0)
            next_q = policy.critic_target.min_q(batch["next_observations"], next_actions)
            td_target = batch["rewards"] + self.gamma * (1.0 - batch["terminations"]) * next_q.float()
        with self.autocast():
            q_values = policy.critic(batch["observations"], batch["actions"]).float()
            critic_loss = (q_values - td_target).pow(2).mean(dim=1).sum()
        gradient_step(policy.critic_optimizer, critic_loss)
        return q_values, critic_loss

    def _update_actor(self, obs: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor | float]:
        """Actor: maximise the first critic, normalised by its mean magnitude, plus behaviour cloning; returns the
        actor's metrics.

        :param obs: normalised observations
        :param actions: dataset actions (in [-1, 1])
        """
        policy = self.policy
        policy.critic.requires_grad_(False)  # only the path to the actions needs gradients
        with self.autocast():
            pi_actions = policy.actor(obs)
            q_pi = policy.critic.q1(obs, pi_actions).float()
            lmbda = self.alpha / q_pi.abs().mean().detach()
            bc_loss = (pi_actions.float() - actions).pow(2).mean()
            actor_loss = -lmbda * q_pi.mean() + bc_loss
        policy.critic.requires_grad_(True)
        gradient_step(policy.actor_optimizer, actor_loss)
        return {
            "train/actor_loss": actor_loss.detach(),
            "train/bc_loss": bc_loss.detach(),
            "train/lambda": lmbda,
            "train/q_pi_mean": q_pi.detach().mean(),
        }

    def _update_targets(self) -> None:
        """Polyak averaging of the target critics and actor towards the trained ones."""
        polyak_update(self.policy.critic.parameters(), self.policy.critic_target.parameters(), self.tau)
        polyak_update(self.policy.actor.parameters(), self.policy.actor_target.parameters(), self.tau)

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        learning_rate = self.lr_schedule(self._current_progress_remaining)
        set_learning_rate(self.policy.critic_optimizer, learning_rate)
        set_learning_rate(self.policy.actor_optimizer, learning_rate)
        q_values, critic_loss = self._update_critic(batch)
        # The base counts updates after train_step: this is update number self._n_updates + 1, as TD3's total_it.
        if (self._n_updates + 1) % self.policy_delay == 0:
            # Reported on every update until the next actor update: the base averages each metric over all updates.
            self._actor_metrics = self._update_actor(batch["observations"], batch["actions"])
            self._update_targets()
        return {
            "train/critic_loss": critic_loss.detach(),
            "train/q_mean": q_values.detach().mean(),
            "train/learning_rate": learning_rate,
            **self._actor_metrics,
        }
