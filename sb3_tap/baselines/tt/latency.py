"""Decision-time measurement of the Trajectory Transformer planner with random weights (no dataset needed).

Planning cost does not depend on the weights: every branch of the beam search (window crops, cache rebuilds, token
counts) depends only on the sizes, so a randomly initialised :class:`~sb3_tap.baselines.tt.tt.TTPolicy` times a
decision like a trained one.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from sb3_tap.baselines.tt.tt import TTPolicy


def random_tt_policy(obs_dim: int, act_dim: int, device: torch.device | str = "cpu", **policy_kwargs: Any) -> TTPolicy:
    """A :class:`TTPolicy` with random weights and uniform bins on [-1, 1], in eval mode.

    :param obs_dim: observation size S
    :param act_dim: action size A (tokens per transition: D = S + A + 2)
    :param device: torch device
    :param policy_kwargs: :class:`TTPolicy` arguments (``n_embd``, ``n_layer``, ``beam_width``, ``expansion``, ...)
    :return: the policy
    """
    observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    policy = TTPolicy(observation_space, action_space, lambda _: 6e-4, **policy_kwargs).to(device)
    policy.set_training_mode(False)
    return policy


def time_tt_decisions(
    policy: TTPolicy,
    n_decisions: int = 3,
    n_warmup: int = 1,
    n_envs: int = 1,
    context_transitions: int = 0,
    seed: int = 0,
) -> dict[str, Any]:
    """Time full planning decisions (one :meth:`TTPolicy.plan` call each, under ``torch.inference_mode``).

    :param policy: the policy (e.g. from :func:`random_tt_policy`)
    :param n_decisions: timed decisions
    :param n_warmup: untimed decisions first (allocator and kernel warm-up)
    :param n_envs: observations planned together (batched search)
    :param context_transitions: past transitions in the prefix (TT's prefix context; at most
        ``max_context_transitions - 1`` are kept after cropping, as in a running episode)
    :param seed: seed of the random observations, context and planning draws
    :return: ``median_s``, ``mean_s``, ``times_s`` (wall clock per decision) and ``cpu_times_s`` (process CPU time per
        decision, less sensitive to other processes on a shared machine)
    """
    generator = torch.Generator(device=policy.device).manual_seed(seed)
    observations = torch.rand(n_envs, policy.obs_dim, generator=generator, device=policy.device) * 2 - 1
    context = None
    if context_transitions > 0:
        shape = (n_envs, context_transitions * policy.transition_dim)
        context = torch.randint(policy.discretizer.n_bins, shape, generator=generator, device=policy.device)
    synchronize = torch.cuda.synchronize if policy.device.type == "cuda" else (lambda: None)
    times, cpu_times = [], []
    for index in range(n_warmup + n_decisions):
        synchronize()
        start, cpu_start = time.perf_counter(), time.process_time()
        policy.plan(observations, generator=generator, context=context)
        synchronize()
        if index >= n_warmup:
            times.append(time.perf_counter() - start)
            cpu_times.append(time.process_time() - cpu_start)
    return {
        "median_s": float(np.median(times)),
        "mean_s": float(np.mean(times)),
        "times_s": times,
        "cpu_times_s": cpu_times,
    }
