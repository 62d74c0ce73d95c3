"""Actor and critic networks shared by the model-free baselines (IQL, CQL, TD3+BC).

All networks work on normalised observations and on actions scaled to [-1, 1], and accept any number of leading batch
dimensions (CQL evaluates its critics on ``(batch, n_actions, dim)`` inputs).
"""

from __future__ import annotations

from typing import Literal, cast

import torch
from stable_baselines3.common.distributions import DiagGaussianDistribution, SquashedDiagGaussianDistribution
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from sb3_tap.common.transformer import ModuleT


def forward_fp32_head(net: nn.Sequential, inputs: torch.Tensor, n_head_modules: int = 1) -> torch.Tensor:
    """Run ``net`` with its last ``n_head_modules`` modules (the output layer) outside autocast, in float32.

    Under bfloat16 autocast a value of a few hundred (discounted locomotion returns) would be rounded to about +-1, the
    size of the TD errors being fitted; the hidden layers, where the compute is, keep running in bfloat16.

    :param net: an MLP ending with its output ``nn.Linear`` (and, e.g., a tanh)
    :param inputs: the MLP's input
    :param n_head_modules: how many trailing modules form the output head
    """
    hidden = net[:-n_head_modules](inputs)
    with torch.autocast(device_type=hidden.device.type, enabled=False):
        return net[-n_head_modules:](hidden.float())


def build_mlp(
    input_dim: int, output_dim: int, net_arch: list[int], activation_fn: type[nn.Module] = nn.ReLU, squash_output: bool = False
) -> nn.Sequential:
    """SB3's :func:`~stable_baselines3.common.torch_layers.create_mlp` as one ``nn.Sequential``.

    :param input_dim: input size
    :param output_dim: output size
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    :param squash_output: end with a tanh
    """
    return nn.Sequential(*create_mlp(input_dim, output_dim, net_arch, activation_fn, squash_output=squash_output))


def hidden_layers(input_dim: int, net_arch: list[int], activation_fn: type[nn.Module], dropout: float = 0.0) -> nn.Sequential:
    """The hidden layers of an MLP (linear + activation each), with dropout after every activation when ``dropout > 0``.

    Without dropout the modules are exactly SB3's ``create_mlp(input_dim, -1, ...)``, so state dicts keep their keys.
    The IQL reference regularises its Adroit actor this way (dropout 0.1 after each hidden activation, training only).

    :param input_dim: input size
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    :param dropout: dropout probability in [0, 1)
    """
    if not 0.0 <= dropout < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
    layers: list[nn.Module] = []
    for module in create_mlp(input_dim, -1, net_arch, activation_fn):  # output_dim -1: hidden layers only
        layers.append(module)
        if dropout > 0.0 and isinstance(module, activation_fn):
            layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class QNetworks(nn.Module):
    """``n_critics`` independent Q(s, a) MLPs (twin Q for ``n_critics=2``), evaluated together.

    :param obs_dim: observation size
    :param action_dim: action size
    :param net_arch: hidden layer sizes of every critic
    :param activation_fn: hidden activation
    :param n_critics: number of critics
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        n_critics: int = 2,
    ) -> None:
        super().__init__()
        if n_critics < 1:
            raise ValueError(f"n_critics must be >= 1, got {n_critics}")
        self.q_networks = nn.ModuleList(build_mlp(obs_dim + action_dim, 1, net_arch, activation_fn) for _ in range(n_critics))

    def forward(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """All critics' values, shape ``(n_critics, *batch_shape)``.

        :param observations: ``(*batch_shape, obs_dim)``
        :param actions: ``(*batch_shape, action_dim)``
        """
        inputs = torch.cat([observations, actions], dim=-1)
        # the ModuleList holds build_mlp's Sequentials (it types its entries as any Module)
        return torch.stack([forward_fp32_head(cast(nn.Sequential, q_net), inputs).squeeze(-1) for q_net in self.q_networks])

    def q1(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The first critic only (TD3's actor loss), shape ``batch_shape``."""
        first = cast(nn.Sequential, self.q_networks[0])  # a build_mlp Sequential, as in forward
        return forward_fp32_head(first, torch.cat([observations, actions], dim=-1)).squeeze(-1)

    def min_q(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Minimum over the critics (clipped double-Q), shape ``batch_shape``."""
        return self(observations, actions).min(dim=0).values


class ValueNetwork(nn.Module):
    """State-value MLP V(s).

    :param obs_dim: observation size
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    """

    def __init__(self, obs_dim: int, net_arch: list[int], activation_fn: type[nn.Module] = nn.ReLU) -> None:
        super().__init__()
        self.net = build_mlp(obs_dim, 1, net_arch, activation_fn)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return forward_fp32_head(self.net, observations).squeeze(-1)


class DeterministicActor(nn.Module):
    """Deterministic policy ``tanh(MLP(s))`` with actions in [-1, 1] (TD3+BC).

    :param obs_dim: observation size
    :param action_dim: action size
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    """

    def __init__(self, obs_dim: int, action_dim: int, net_arch: list[int], activation_fn: type[nn.Module] = nn.ReLU) -> None:
        super().__init__()
        self.net = build_mlp(obs_dim, action_dim, net_arch, activation_fn, squash_output=True)

    def forward(self, observations: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        return forward_fp32_head(self.net, observations, n_head_modules=2)  # the output Linear and its tanh


class GaussianActor(nn.Module):
    """Gaussian policy over actions in [-1, 1], in the two forms the baselines need.

    - ``squash="distribution"`` (SAC, CQL): a diagonal Gaussian whose samples go through tanh
      (:class:`~stable_baselines3.common.distributions.SquashedDiagGaussianDistribution`, with the tanh change-of-variable
      correction in the log-probability).
    - ``squash="mean"`` (the IQL reference's locomotion actor): tanh is applied to the mean only and the log-probability
      is that of a plain Gaussian; dataset actions at the bounds then need no ``atanh`` clipping. Samples are clipped to
      [-1, 1].

    The deterministic action is the (squashed) mean in both forms.

    :param obs_dim: observation size
    :param action_dim: action size
    :param net_arch: hidden layer sizes
    :param activation_fn: hidden activation
    :param squash: where the tanh goes (see above)
    :param state_dependent_std: a log-std head (SAC) rather than one learned log-std per action dimension (IQL)
    :param log_std_bounds: the log-std is clamped to this range
    :param dropout: dropout after each hidden activation while training (the IQL reference's Adroit actor: 0.1)
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        squash: Literal["distribution", "mean"] = "distribution",
        state_dependent_std: bool = True,
        log_std_bounds: tuple[float, float] = (-20.0, 2.0),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if squash not in ("distribution", "mean"):
            raise ValueError(f"squash must be 'distribution' or 'mean', got {squash!r}")
        self.action_dim = action_dim
        self.squash = squash
        self.state_dependent_std = state_dependent_std
        self.log_std_bounds = (float(log_std_bounds[0]), float(log_std_bounds[1]))
        # the heads below read the hidden layers' features
        self.latent = hidden_layers(obs_dim, net_arch, activation_fn, dropout)
        last = net_arch[-1] if net_arch else obs_dim
        self.mu = nn.Linear(last, action_dim)
        if state_dependent_std:
            self.log_std: nn.Module | nn.Parameter = nn.Linear(last, action_dim)
        else:
            self.log_std = nn.Parameter(torch.zeros(action_dim))
        self.action_dist: DiagGaussianDistribution = (
            SquashedDiagGaussianDistribution(action_dim) if squash == "distribution" else DiagGaussianDistribution(action_dim)
        )

    def mean_log_std(self, observations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The Gaussian's mean (already tanh-ed for ``squash="mean"``) and clamped log-std."""
        features = self.latent(observations)
        # Heads in float32 (see forward_fp32_head): log-probabilities feed the entropy tuning and CQL's importance weights.
        with torch.autocast(device_type=features.device.type, enabled=False):
            features = features.float()
            mean = self.mu(features)
            if self.squash == "mean":
                mean = torch.tanh(mean)
            if isinstance(self.log_std, nn.Parameter):
                log_std = self.log_std.expand_as(mean)
            else:
                log_std = self.log_std(features)
        return mean, log_std.clamp(*self.log_std_bounds)

    def distribution(self, observations: torch.Tensor) -> DiagGaussianDistribution:
        """The action distribution at ``(batch, obs_dim)`` observations (SB3 distribution object, parameters set).

        SB3's distributions sum log-probabilities over dimension 1, so callers with more batch dimensions flatten first.
        """
        return self.action_dist.proba_distribution(*self.mean_log_std(observations))

    def action_log_prob(self, observations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action sample in [-1, 1] and its log-probability (summed over action dimensions)."""
        batch_shape = observations.shape[:-1]
        mean, log_std = self.mean_log_std(observations.reshape(-1, observations.shape[-1]))
        actions, log_prob = self.action_dist.log_prob_from_params(mean, log_std)
        if self.squash == "mean":
            actions = actions.clamp(-1.0, 1.0)
        return actions.view(*batch_shape, self.action_dim), log_prob.view(batch_shape)

    def log_prob(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Log-probability of given actions in [-1, 1] (e.g. the dataset's), summed over action dimensions."""
        batch_shape = observations.shape[:-1]
        distribution = self.distribution(observations.reshape(-1, observations.shape[-1]))
        actions = actions.reshape(-1, self.action_dim)
        if self.squash == "distribution":
            # atanh is infinite at +-1; dataset actions often sit exactly on the bounds.
            actions = actions.clamp(-1.0 + 1e-4, 1.0 - 1e-4)
        return distribution.log_prob(actions).view(batch_shape)

    def forward(self, observations: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        batch_shape = observations.shape[:-1]
        mean, log_std = self.mean_log_std(observations.reshape(-1, observations.shape[-1]))
        if not bool(torch.isfinite(mean).all() and torch.isfinite(log_std).all()):
            # (observations far outside the data overflow the network) torch's Normal would refuse its parameters with
            # an error about its internals: NaN actions instead, which the policy's predict refuses with a clear error
            return torch.full_like(mean, float("nan")).view(*batch_shape, self.action_dim)
        actions = self.action_dist.actions_from_params(mean, log_std, deterministic=deterministic)
        if self.squash == "mean":
            actions = actions.clamp(-1.0, 1.0)
        return actions.view(*batch_shape, self.action_dim)


def split_net_arch(net_arch: list[int] | dict[str, list[int]] | None, keys: tuple[str, ...]) -> dict[str, list[int]]:
    """Hidden sizes per network: one list for all, or a dict (SB3 style, e.g. ``dict(pi=[256, 256], qf=[256, 256])``).

    :param net_arch: None (256x256 everywhere), a list, or a dict with some of ``keys``
    :param keys: the networks of the policy (``"pi"``, ``"qf"``, ``"vf"``)
    """
    if net_arch is None:
        net_arch = [256, 256]
    if isinstance(net_arch, dict):
        unknown = set(net_arch) - set(keys)
        if unknown:
            raise ValueError(f"net_arch keys must be among {list(keys)}, got unknown {sorted(unknown)}")
        return {key: list(net_arch.get(key, [256, 256])) for key in keys}
    return {key: list(net_arch) for key in keys}


def set_learning_rate(optimizer: torch.optim.Optimizer, learning_rate: float) -> None:
    """Set the learning rate of every parameter group of ``optimizer``.

    :param optimizer: the optimizer
    :param learning_rate: the new learning rate
    """
    for group in optimizer.param_groups:
        group["lr"] = learning_rate


def freeze(module: ModuleT) -> ModuleT:
    """Turn off gradients of a target network (updated by Polyak averaging only) and return it."""
    module.requires_grad_(False)
    return module
