"""TAP's optional expectile value critic and the ``bootstrap="critic"`` planning setting that uses it.

Not in the paper. ``TAP(value_critic=True)`` (or :meth:`ValueCriticTraining.add_value_critic` on a trained model) also
trains IQL's V(s) and twin Q(s, a) (:mod:`sb3_tap.common.expectile`) on the dataset's transitions through both stages,
``updates`` per update (``value_critic=dict(expectile=..., updates=..., batch_size=..., learning_rate=...)``: the
:class:`ValueCriticOptions`), with its own networks and optimizers and the rewards the windows hold (termination
penalty included); under ``bootstrap="critic"`` the planner values a candidate's last decoded state with that V instead
of the decoded return-to-go (:data:`sb3_tap.tap.planning.BOOTSTRAPS`).

Measured on 4 hopper models (20 paired episodes each: +36.6, -54.0, -36.4 and +0.6 points) and on the sparse reward of
PointMaze (one model per maze, 30 paired episodes, expectile 0.9: UMaze +3.7 +- 4.1, Medium +15.3 +- 6.3 in score and
no gain in success; studies/mazes/README.md) and on pen (one model, 30 paired episodes, expectile 0.7: -5.0 +- 24.5;
studies/adroit/README.md), no profile uses it: it is kept, in this module alone, until more maze models agree; the
planner sees it only through its ``state_value`` hook. The score study's other uses of the critic (the ``"critic"``
planner, ``first_action_advantage``, the advantage-weighted prior) are deleted and reproducible at the git tag
``score-study-v1``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3.common.utils import polyak_update

from sb3_tap.common.expectile import ExpectileCritic, expectile_loss, td_target, twin_q_loss
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.common.settings import is_integer, is_number
from sb3_tap.common.updates import gradient_step
from sb3_tap.data import EpisodeData, TrajectoryWindows, Transitions
from sb3_tap.tap.planning import PlannerConfig, StateValue

if TYPE_CHECKING:
    from sb3_tap.tap.policies import TAPPolicy

#: Polyak coefficient of the value critic's target Q networks (IQL's).
CRITIC_TAU = 0.005


@dataclass(frozen=True)
class ValueCriticOptions:
    """How TAP trains its value critic (``TAP(value_critic=...)``: True for these defaults, or a mapping of some of them).

    :param expectile: expectile of the value regression (IQL's 0.7 for locomotion)
    :param updates: critic updates per update of ``learn`` (each on its own minibatch)
    :param batch_size: transitions per critic minibatch
    :param learning_rate: Adam learning rate of the critic's Q and V networks (constant)
    """

    expectile: float = 0.7
    updates: int = 2
    batch_size: int = 256
    learning_rate: float = 3e-4

    def validate(self) -> None:
        """Raise a ValueError naming the option, what it takes and the value given, for a value TAP cannot train with."""
        if not is_number(self.expectile) or not 0.0 < self.expectile < 1.0:
            raise ValueError(f"value_critic.expectile must be a number in (0, 1), got {self.expectile!r}")
        for name in ("updates", "batch_size"):
            value = getattr(self, name)
            if not is_integer(value) or value < 1:
                raise ValueError(f"value_critic.{name} must be an integer >= 1, got {value!r}")
        rate = self.learning_rate
        if not is_number(rate) or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f"value_critic.learning_rate must be a finite number > 0, got {rate!r}")


#: The options of ``value_critic`` given as a mapping.
CRITIC_OPTIONS = tuple(field.name for field in fields(ValueCriticOptions))


def value_critic_options(value: Any) -> ValueCriticOptions | None:
    """TAP's ``value_critic`` argument as options: None for no critic (False or None), the defaults for True, the
    defaults updated by a mapping of some of :data:`CRITIC_OPTIONS` (an empty one included), checked.

    :param value: False, True, None, a mapping, or :class:`ValueCriticOptions`
    :raises ValueError: naming what is expected and what was given
    """
    if value is None or (isinstance(value, bool | np.bool_) and not value):
        return None
    if isinstance(value, bool | np.bool_):
        options = ValueCriticOptions()
    elif isinstance(value, ValueCriticOptions):
        options = value
    elif isinstance(value, Mapping):
        unknown = sorted(str(name) for name in value if name not in CRITIC_OPTIONS)
        if unknown:
            raise ValueError(
                f"value_critic: unknown option(s) {', '.join(unknown)}; expected some of: {', '.join(CRITIC_OPTIONS)}"
            )
        options = ValueCriticOptions(**value)
    else:
        raise ValueError(
            f"value_critic must be True, False or a mapping of some of {', '.join(CRITIC_OPTIONS)}, got {value!r}"
        )
    options.validate()
    return options


#: TAP's attributes of the value critic before they became the one ``value_critic`` (model files saved before).
_OLD_CRITIC_ATTRIBUTES = {f"critic_{name}": name for name in CRITIC_OPTIONS}


def critic_options_from_old_attributes(settings: dict[str, Any]) -> dict[str, Any]:
    """A model file's TAP attributes with the former ``value_critic`` (a flag) and ``critic_expectile``,
    ``critic_updates``, ``critic_batch_size``, ``critic_learning_rate`` as the one ``value_critic`` of today (None
    when the flag was off: the options trained nothing then). A converter of ``TAP.removed_settings``.

    :param settings: attribute name -> value, as read from the file
    """
    converted = {name: value for name, value in settings.items() if name not in _OLD_CRITIC_ATTRIBUTES}
    flag = settings.get("value_critic", False)
    if isinstance(flag, bool | np.bool_):  # a file that also holds today's value_critic keeps it
        options = {new: settings[old] for old, new in _OLD_CRITIC_ATTRIBUTES.items() if old in settings}
        converted["value_critic"] = ValueCriticOptions(**options) if flag else None
    return converted


#: The error of ``bootstrap="critic"`` on a model without a value critic.
NO_CRITIC = (
    "bootstrap='critic' plans with the value critic, but this model has none: expected a model trained with "
    "TAP(value_critic=True) or given one by TAP.add_value_critic(), got value_critic=False"
)


def bootstrap_value(planning: PlannerConfig, critic: ExpectileCritic | None) -> StateValue | None:
    """The planner's ``state_value`` under these settings: the critic's V under ``bootstrap="critic"``, else None.

    :raises ValueError: for ``bootstrap="critic"`` on a model without a critic
    """
    if planning.bootstrap != "critic":
        return None
    if critic is None:
        raise ValueError(NO_CRITIC)
    return critic.value


def build_critic(policy: TAPPolicy, net_arch: list[int]) -> ExpectileCritic:
    """Give ``policy`` a fresh value critic and its two Adam optimizers (``value_critic`` from then on; saved with it).

    :param policy: the policy (its ``critic_learning_rate`` is the optimizers')
    :param net_arch: hidden sizes of the critic's Q and V networks
    """
    policy.value_critic, policy.critic_net_arch = True, list(net_arch)
    policy.critic = ExpectileCritic(policy.obs_dim, policy.action_dim, policy.critic_net_arch).to(policy.device)
    policy.critic_q_optimizer = torch.optim.Adam(policy.critic.q.parameters(), lr=policy.critic_learning_rate)
    policy.critic_v_optimizer = torch.optim.Adam(policy.critic.v.parameters(), lr=policy.critic_learning_rate)
    return policy.critic


def critic_transitions(policy: TAPPolicy, episodes: EpisodeData, windows: TrajectoryWindows, fitted: bool) -> ArraySampler:
    """The value critic's transitions: states and actions in the token normalisation (the planner feeds it decoded
    states), the windows' rewards (termination penalty included) over the value column's std.

    :param policy: the policy holding the critic (its ``value_scale`` is set from the statistics unless ``fitted``)
    :param episodes: the dataset's episodes
    :param windows: their training windows (their rewards)
    :param fitted: whether the model's normalisation (and the critic's value scale with it) is fitted already
    """
    assert policy.critic is not None
    stats = policy.normalization()
    if not fitted:
        policy.critic.value_scale.fill_(float(stats.value_std))
    scale = float(policy.critic.value_scale)
    transitions = Transitions.from_episodes(episodes)
    arrays = {
        "observations": stats.normalize_observation(transitions.observations),
        "actions": stats.normalize_action(transitions.actions),
        "rewards": windows.rewards / scale,
        "next_observations": stats.normalize_observation(transitions.next_observations),
        "terminations": transitions.terminations,
    }
    return ArraySampler({k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}, policy.device)


class ValueCriticTraining:
    """TAP's training of the value critic (a mixin of :class:`~sb3_tap.tap.TAP`, which calls :meth:`_critic_step` after
    every update when ``value_critic`` is set and builds ``_critic_sampler`` with its windows)."""

    policy: TAPPolicy
    value_critic: ValueCriticOptions | None
    gamma: float
    _critic_sampler: ArraySampler | None
    _sampler: ArraySampler | None
    _generator: torch.Generator | None

    if TYPE_CHECKING:

        def _training_sampler(self) -> ArraySampler: ...  # OfflineAlgorithm's

    def add_value_critic(self, net_arch: list[int] | None = None, options: bool | Mapping[str, Any] = True) -> None:
        """Give a model trained without one a fresh value critic (``value_critic`` set from now on; saved with the
        model). The critic is independent of the VQ-VAE and the prior, so :meth:`train_value_critic` can then fit it
        to the dataset without changing what the model plans with under ``bootstrap="decoded"``.

        :param net_arch: hidden sizes of its Q and V networks (default: IQL's 256 x 256)
        :param options: how it trains, as TAP's ``value_critic`` takes it (True: :class:`ValueCriticOptions`' defaults)
        """
        if self.policy.critic is not None:
            raise ValueError("this model already has a value critic: expected a model trained with value_critic=False")
        critic_options = value_critic_options(options)
        if critic_options is None:
            raise ValueError(f"options must be True or a mapping of value_critic options, got {options!r}")
        self.policy.critic_learning_rate = critic_options.learning_rate
        critic = build_critic(self.policy, net_arch if net_arch is not None else [256, 256])
        critic.value_scale.fill_(float(self.policy.normalization().value_std))
        self.value_critic = critic_options
        self._sampler = self._critic_sampler = None  # the next minibatch builds the critic's transitions with the windows

    def train_value_critic(self, n_updates: int) -> dict[str, float]:
        """Train only the value critic, ``n_updates`` times ``value_critic.updates`` updates, on the model's dataset (e.g.
        after :meth:`add_value_critic`); returns the last update's losses.

        :param n_updates: how many critic steps (each of ``value_critic.updates`` minibatches)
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
        """``value_critic.updates`` updates of the value critic, each on a fresh minibatch of transitions (in float32: the
        networks are small)."""
        if self._critic_sampler is None:
            self._training_sampler()  # builds the critic's transitions with the windows (outside learn, too)
        assert self._critic_sampler is not None and self.policy.critic is not None and self.value_critic is not None
        critic, options = self.policy.critic, self.value_critic
        for _ in range(options.updates):
            batch = self._critic_sampler.sample(options.batch_size, self._generator)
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
        assert self.policy.critic is not None and self.value_critic is not None
        value = self.policy.critic.v(obs)
        loss = expectile_loss(target_q - value, self.value_critic.expectile)
        gradient_step(self.policy.critic_v_optimizer, loss)
        return value, loss

    def _update_critic_q(self, batch: dict[str, torch.Tensor], next_value: torch.Tensor) -> torch.Tensor:
        """Q: the one-step target through V(s'), never through an action outside the data; returns the loss."""
        assert self.policy.critic is not None
        target = td_target(batch["rewards"], batch["terminations"], next_value, self.gamma)
        loss = twin_q_loss(self.policy.critic.q(batch["observations"], batch["actions"]), target)
        gradient_step(self.policy.critic_q_optimizer, loss)
        return loss
