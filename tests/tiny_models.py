"""Constructor settings of tiny models of every algorithm, shared by the tests that run them all (seconds per model)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from sb3_tap.baselines import BC, CQL, IQL, TD3BC
from sb3_tap.baselines.tt import TT
from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.tap import TAP, TAPPolicy
from sb3_tap.tap.planning import PlannerConfig

SMALL_BASELINE: dict[str, Any] = {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 32, "seed": 0}

TINY_SETTINGS: dict[type[OfflineAlgorithm], dict[str, Any]] = {
    TAP: dict(
        policy_kwargs=dict(n_layer=1, n_head=2, n_embd=16, code_dim=8, n_codes=8, dropout=0.0),
        batch_size=16,
        sequence_length=6,
        horizon=6,
        beam_width=2,
        expansion=2,
        seed=0,
    ),
    TT: dict(
        policy_kwargs=dict(n_embd=8, n_layer=1, n_head=1, n_bins=8, sequence_length=3, max_context_transitions=2, horizon=2),
        batch_size=16,
        seed=0,
    ),
    BC: SMALL_BASELINE,
    IQL: SMALL_BASELINE,
    CQL: SMALL_BASELINE,
    TD3BC: SMALL_BASELINE,
}


def tiny_settings(algorithm: type[OfflineAlgorithm], **overrides: Any) -> dict[str, Any]:
    """The tiny settings of ``algorithm`` with ``overrides`` on top."""
    return {**TINY_SETTINGS[algorithm], **overrides}


#: A TAP run of the zoo (sweep / train -params) that trains and evaluates in seconds.
TINY_ZOO_TAP_PARAMS = {
    "n_timesteps": 20,
    "batch_size": 32,
    "sequence_length": 12,
    "horizon": 6,
    "beam_width": 4,
    "expansion": 2,
    "policy_kwargs": {"n_layer": 1, "n_embd": 32, "n_codes": 16, "code_dim": 32},
    "eval_freq": 10,
    "checkpoint_freq": 10,
}


def random_tap_policy(obs_dim: int, act_dim: int, policy_kwargs: dict[str, Any], **planner_kwargs: Any) -> TAPPolicy:
    """A randomly initialised (seed 0) TAP policy with non-trivial normalisation statistics and a decoder and prior
    scaled up, so that plans differ and the beam's ranking matters (horizon 9, B 4, E 3 unless given)."""
    torch.manual_seed(0)
    config = PlannerConfig(**{"horizon": 9, "beam_width": 4, "expansion": 3, **planner_kwargs})
    policy = TAPPolicy(
        spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        lambda _: 1e-3,
        planning=config,
        **policy_kwargs,
    )
    token_dim = obs_dim + act_dim + 3
    policy.token_mean.copy_(torch.linspace(-1, 1, token_dim) * torch.tensor([1.0] * (token_dim - 1) + [0.0]))
    policy.token_std.copy_(torch.linspace(0.5, 2, token_dim) ** torch.tensor([1.0] * (token_dim - 1) + [0.0]))
    with torch.no_grad():
        policy.vqvae.head.weight.mul_(20)
        policy.prior.head.weight.mul_(30)
    return policy.eval()


def assert_batched_plans_match_single(policy: TAPPolicy, observations: torch.Tensor) -> None:
    """Planning a batch of observations gives every observation the plan it gets alone (codes and steps)."""
    batched = policy.plan(observations, deterministic=True)
    for i in range(len(observations)):
        single = policy.plan(observations[i : i + 1], deterministic=True)
        assert torch.equal(single.codes[0], batched.codes[i])
        torch.testing.assert_close(single.trajectory[0], batched.trajectory[i], atol=1e-5, rtol=1e-5)
