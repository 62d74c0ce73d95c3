"""Behaviour cloning: regress the dataset's actions from its states (deterministic MSE or a Gaussian likelihood)."""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_tap.common.policies import OfflinePolicy
from sb3_tap.common.transition_algorithm import TransitionOfflineAlgorithm
from sb3_tap.common.updates import gradient_step


class BCPolicy(OfflinePolicy):
    """MLP policy with tanh-squashed outputs in [-1, 1].

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule (its initial value sets the Adam learning rate)
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    :param gaussian: learn a state-dependent Gaussian (maximum likelihood) instead of a deterministic regression
    """

    constructor_attributes: ClassVar[tuple[str, ...]] = ("net_arch", "activation_fn", "gaussian")

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        gaussian: bool = False,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=True)
        self.net_arch = net_arch if net_arch is not None else [256, 256]
        self.activation_fn = activation_fn
        self.gaussian = gaussian
        out_dim = 2 * self.action_dim if gaussian else self.action_dim
        self.net = nn.Sequential(*create_mlp(self.obs_dim, out_dim, self.net_arch, activation_fn))
        self.distribution = SquashedDiagGaussianDistribution(self.action_dim) if gaussian else None
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr_schedule(1))

    def _mean_log_std(self, normalized_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(normalized_obs).chunk(2, dim=-1)
        return mean, log_std.clamp(-5.0, 2.0)

    def loss(self, normalized_obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """MSE to the [-1, 1]-scaled dataset actions, or their negative log-likelihood for the Gaussian head."""
        if self.distribution is None:
            return ((torch.tanh(self.net(normalized_obs)) - actions) ** 2).mean()
        mean, log_std = self._mean_log_std(normalized_obs)
        eps = 1e-4  # keep atanh finite for actions at the bounds
        log_prob = self.distribution.proba_distribution(mean, log_std).log_prob(actions.clamp(-1 + eps, 1 - eps))
        return -log_prob.mean()

    # a tensor, never SB3's dict of tensors: OfflinePolicy refuses all observation spaces but flat Boxes
    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:  # type: ignore[override]
        normalized = self.normalize_observation(observation.float())
        if self.distribution is None:
            return torch.tanh(self.net(normalized))
        mean, log_std = self._mean_log_std(normalized)
        return self.distribution.actions_from_params(mean, log_std, deterministic=deterministic)


class BC(TransitionOfflineAlgorithm):
    """Behaviour cloning on a Minari dataset (see :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm`).

    :param policy: ``"MlpPolicy"`` or a :class:`BCPolicy` subclass
    :param dataset: Minari id, list of ids or ``MinariDataset``
    :param learning_rate: Adam learning rate
    :param batch_size: minibatch size
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": BCPolicy}
    policy: BCPolicy

    def __init__(
        self,
        policy: str | type[BCPolicy] = "MlpPolicy",
        dataset: Any = None,
        learning_rate: float | Schedule = 1e-3,
        batch_size: int = 256,
        **kwargs: Any,
    ) -> None:
        super().__init__(policy, dataset, learning_rate=learning_rate, batch_size=batch_size, **kwargs)

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        self._update_learning_rate(self.policy.optimizer)
        with self.autocast():
            loss = self.policy.loss(batch["observations"], batch["actions"])
        gradient_step(self.policy.optimizer, loss)
        return {"train/actor_loss": loss.detach()}
