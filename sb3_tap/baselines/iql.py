"""Implicit Q-Learning (Kostrikov, Nair & Levine, ICLR 2022), in the package's offline API.

IQL never queries the critic on actions outside the dataset:

- V(s) is fitted by expectile regression (expectile ``tau`` = 0.7) to the target critic's min Q(s, a) on dataset actions,
  so V approaches an upper expectile of Q over the behaviour policy's actions (an in-sample "max");
- Q(s, a) regresses ``r + gamma * (1 - done) * V(s')`` (twin critics, Polyak-averaged target);
- the actor is extracted by advantage-weighted regression: maximise ``exp(beta * (Q - V)) * log pi(a | s)`` on dataset
  actions, weights clipped at 100, with a cosine-decayed learning rate.

Updates follow the reference's order: value, then actor and critic with the new value, then the target critic.
Defaults are the paper's locomotion settings; ``reward_scaling="locomotion"`` applies its reward normalisation
``1000 / (max episode return - min episode return)`` (leave None for other domains, e.g. sparse rewards).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal, cast

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import polyak_update
from torch import nn

from sb3_tap.common.expectile import advantage_weights, expectile_loss, td_target, twin_q_loss
from sb3_tap.common.mlp import (
    DeterministicActor,
    GaussianActor,
    QNetworks,
    ValueNetwork,
    freeze,
    set_learning_rate,
    split_net_arch,
)
from sb3_tap.common.policies import OfflinePolicy
from sb3_tap.common.transition_algorithm import TransitionOfflineAlgorithm
from sb3_tap.common.updates import gradient_step


class IQLPolicy(OfflinePolicy):
    """Actor, twin critic (+ target) and value network of IQL, each with its own Adam optimizer.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param lr_schedule: learning-rate schedule of the critic and value networks (its initial value sets Adam's)
    :param actor_learning_rate: initial actor learning rate (the algorithm schedules it)
    :param net_arch: hidden sizes, a list for all networks or ``dict(pi=..., qf=..., vf=...)``
    :param activation_fn: hidden activation
    :param n_critics: number of critics (min over them)
    :param deterministic_actor: a deterministic tanh actor trained by advantage-weighted MSE instead of the Gaussian
    :param log_std_bounds: clamp range of the Gaussian actor's state-independent log-std
    :param actor_dropout: dropout after each hidden activation of the Gaussian actor while training (the reference's
        Adroit setting: 0.1; 0 elsewhere)
    """

    constructor_attributes: ClassVar[tuple[str, ...]] = (
        "actor_learning_rate",
        "net_arch",
        "activation_fn",
        "n_critics",
        "deterministic_actor",
        "log_std_bounds",
        "actor_dropout",
    )

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        actor_learning_rate: float | None = None,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        n_critics: int = 2,
        deterministic_actor: bool = False,
        log_std_bounds: tuple[float, float] = (-5.0, 2.0),
        actor_dropout: float = 0.0,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=True)
        if actor_dropout and deterministic_actor:
            raise ValueError(
                f"actor_dropout applies to the Gaussian actor; got actor_dropout={actor_dropout!r} with "
                "deterministic_actor=True (set one of them to its default)"
            )
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.n_critics = n_critics
        self.deterministic_actor = deterministic_actor
        self.log_std_bounds = log_std_bounds
        self.actor_dropout = actor_dropout
        self.actor_learning_rate = actor_learning_rate
        arch = split_net_arch(net_arch, ("pi", "qf", "vf"))
        if deterministic_actor:
            self.actor: nn.Module = DeterministicActor(self.obs_dim, self.action_dim, arch["pi"], activation_fn)
        else:
            # The reference locomotion actor: tanh on the mean, one learned log-std per action dimension.
            self.actor = GaussianActor(
                self.obs_dim,
                self.action_dim,
                arch["pi"],
                activation_fn,
                squash="mean",
                state_dependent_std=False,
                log_std_bounds=log_std_bounds,
                dropout=actor_dropout,
            )
        self.critic = QNetworks(self.obs_dim, self.action_dim, arch["qf"], activation_fn, n_critics)
        self.critic_target = freeze(QNetworks(self.obs_dim, self.action_dim, arch["qf"], activation_fn, n_critics))
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.value = ValueNetwork(self.obs_dim, arch["vf"], activation_fn)
        critic_lr = lr_schedule(1)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=actor_learning_rate or critic_lr)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)
        self.value_optimizer = torch.optim.Adam(self.value.parameters(), lr=critic_lr)

    def actor_log_prob(self, normalized_obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Per-sample log-likelihood of dataset actions (minus the squared error for the deterministic actor)."""
        if self.deterministic_actor:
            return -(self.actor(normalized_obs) - actions).pow(2).sum(dim=-1)
        return cast(GaussianActor, self.actor).log_prob(normalized_obs, actions)  # not deterministic: the Gaussian one

    # a tensor, never SB3's dict of tensors: OfflinePolicy refuses all observation spaces but flat Boxes
    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:  # type: ignore[override]
        return self.actor(self.normalize_observation(observation.float()), deterministic=deterministic)


class IQL(TransitionOfflineAlgorithm):
    """Implicit Q-Learning on a Minari dataset (see :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm`).

    :param policy: ``"MlpPolicy"`` or an :class:`IQLPolicy` subclass
    :param dataset: Minari id, list of ids or ``MinariDataset``
    :param learning_rate: critic and value learning rate (constant or schedule)
    :param actor_learning_rate: initial actor learning rate (None: ``learning_rate``'s initial value)
    :param actor_lr_schedule: ``"cosine"`` (the reference: decays to 0 over the ``learn`` call) or ``"constant"``
    :param batch_size: minibatch size
    :param gamma: discount factor
    :param tau: Polyak coefficient of the target critic
    :param expectile: expectile of the value regression
    :param temperature: inverse temperature beta of the advantage weights ``exp(beta * A)``
    :param max_weight: advantage weights are clipped at this value
    :param reward_scaling: ``"locomotion"`` (``1000 / (max - min episode return)``), a constant factor, or None
    :param kwargs: the remaining :class:`~sb3_tap.common.transition_algorithm.TransitionOfflineAlgorithm` arguments
        (``reward_bias``: ``-1`` on AntMaze, as the reference) and those of
        :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm`
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": IQLPolicy}
    #: set by _make_policy from the algorithm's settings (the actor's rate is the algorithm's at every update anyway)
    policy_arguments: ClassVar[tuple[str, ...]] = ("actor_learning_rate",)
    policy: IQLPolicy
    policy_class: type[IQLPolicy]

    def __init__(
        self,
        policy: str | type[IQLPolicy] = "MlpPolicy",
        dataset: Any = None,
        learning_rate: float | Schedule = 3e-4,
        actor_learning_rate: float | None = None,
        actor_lr_schedule: Literal["cosine", "constant"] = "cosine",
        batch_size: int = 256,
        gamma: float = 0.99,
        tau: float = 0.005,
        expectile: float = 0.7,
        temperature: float = 3.0,
        max_weight: float = 100.0,
        reward_scaling: Literal["locomotion"] | float | None = None,
        **kwargs: Any,
    ) -> None:
        if actor_lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"actor_lr_schedule must be 'cosine' or 'constant', got {actor_lr_schedule!r}")
        if not 0.0 < expectile < 1.0:
            raise ValueError(f"expectile must be in (0, 1), got {expectile}")
        self.actor_learning_rate = actor_learning_rate
        self.actor_lr_schedule = actor_lr_schedule
        self.gamma = gamma
        self.tau = tau
        self.expectile = expectile
        self.temperature = temperature
        self.max_weight = max_weight
        super().__init__(
            policy, dataset, learning_rate=learning_rate, batch_size=batch_size, reward_scaling=reward_scaling, **kwargs
        )

    def _make_policy(self) -> IQLPolicy:
        kwargs = {"actor_learning_rate": self.actor_learning_rate, **self.policy_kwargs}
        return self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **kwargs)

    def _learning_rates(self) -> tuple[float, float]:
        """Current (critic/value, actor) learning rates."""
        progress = self._current_progress_remaining
        critic_lr = self.lr_schedule(progress)
        actor_lr = self.actor_learning_rate if self.actor_learning_rate is not None else self.lr_schedule(1.0)
        if self.actor_lr_schedule == "cosine":
            # optax.cosine_decay_schedule over the whole run, as in the reference: 1 at the start, 0 at the end.
            actor_lr *= 0.5 * (1.0 + math.cos(math.pi * (1.0 - progress)))
        return critic_lr, actor_lr

    def _update_value(self, obs: torch.Tensor, target_q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Value: expectile regression towards the target critic on dataset actions; returns ``(V(s), loss)``.

        :param obs: normalised observations
        :param target_q: the target critics' minimum at the dataset actions
        """
        with self.autocast():
            value = self.policy.value(obs).float()
            value_loss = expectile_loss(target_q - value, self.expectile)
        gradient_step(self.policy.value_optimizer, value_loss)
        return value, value_loss

    def _update_actor(
        self, obs: torch.Tensor, actions: torch.Tensor, advantage: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Actor: advantage-weighted regression, weights ``exp(beta A)`` clipped; returns ``(weights, loss)``.

        :param obs: normalised observations
        :param actions: dataset actions (in [-1, 1])
        :param advantage: ``Q_target(s, a) - V(s)`` with the updated value
        """
        weights = advantage_weights(advantage, self.temperature, self.max_weight)
        with self.autocast():
            log_prob = self.policy.actor_log_prob(obs, actions).float()
            actor_loss = -(weights * log_prob).mean()
        gradient_step(self.policy.actor_optimizer, actor_loss)
        return weights, actor_loss

    def _update_critic(self, batch: dict[str, torch.Tensor], next_value: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Critic: one-step TD target through V(s'), never through an action the dataset does not contain; returns
        ``(Q(s, a), loss)``.

        :param batch: the minibatch
        :param next_value: ``V(s')`` of the updated value
        """
        target = td_target(batch["rewards"], batch["terminations"], next_value, self.gamma)
        with self.autocast():
            q_values = self.policy.critic(batch["observations"], batch["actions"]).float()
            critic_loss = twin_q_loss(q_values, target)
        gradient_step(self.policy.critic_optimizer, critic_loss)
        return q_values, critic_loss

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        policy = self.policy
        critic_lr, actor_lr = self._learning_rates()
        set_learning_rate(policy.critic_optimizer, critic_lr)
        set_learning_rate(policy.value_optimizer, critic_lr)
        set_learning_rate(policy.actor_optimizer, actor_lr)
        obs, actions = batch["observations"], batch["actions"]

        with torch.no_grad(), self.autocast():
            target_q = policy.critic_target.min_q(obs, actions).float()
        value, value_loss = self._update_value(obs, target_q)
        with torch.no_grad(), self.autocast():  # the actor's and the critic's targets use the updated value
            advantage = target_q - policy.value(obs).float()
            next_value = policy.value(batch["next_observations"]).float()
        weights, actor_loss = self._update_actor(obs, actions, advantage)
        q_values, critic_loss = self._update_critic(batch, next_value)
        polyak_update(policy.critic.parameters(), policy.critic_target.parameters(), self.tau)

        metrics: dict[str, torch.Tensor | float] = {
            "train/value_loss": value_loss.detach(),
            "train/critic_loss": critic_loss.detach(),
            "train/actor_loss": actor_loss.detach(),
            "train/q_mean": q_values.detach().mean(),
            "train/v_mean": value.detach().mean(),
            "train/advantage_mean": advantage.mean(),
            "train/advantage_std": advantage.std(),
            "train/weight_mean": weights.mean(),
            "train/weight_std": weights.std(),
            "train/weight_max": weights.max(),
            "train/learning_rate": critic_lr,
            "train/actor_learning_rate": actor_lr,
        }
        if not policy.deterministic_actor:
            log_std = cast(nn.Parameter, policy.actor.log_std)  # IQL's Gaussian actor learns one per action dimension
            metrics["train/actor_log_std"] = log_std.detach().clamp(*policy.log_std_bounds).mean()
        return metrics
