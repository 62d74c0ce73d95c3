"""What TAP's planner does at a batch of states: how peaked its prior is, how often the OOD penalty binds, how far the
chosen plan's predicted return sits above the data's, and how far its first action sits from the data's.

These are the measurements of issue 36: a TAP run that scores at its dataset's own level (it imitates the data)
differs from one that plans above it in these figures. :func:`planning_diagnostics` computes them by planning the
given observations with the model's own planner and settings (``TAPPolicy.plan(..., record=True)``: the same search,
which also keeps the prior's first-code distribution and the last step's penalised share, :class:`SearchRecord`).
With ``deterministic=True`` (evaluation's default) every observation is planned with the generator the evaluation used
for it, so the plans are the ones the evaluation executed.

``sb3-tap evaluate`` prints them for a TAP run whose score is not above the dataset's own score by more than its
standard error (``sb3_tap.zoo.tables.adds_nothing_over_data``, the check the sweep tables mark such cells with).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from gymnasium import spaces

from sb3_tap.data import EpisodeData
from sb3_tap.data.windows import apply_termination_penalty, discounted_returns_to_go
from sb3_tap.tap.planning import Plan

if TYPE_CHECKING:
    from sb3_tap.tap.tap import TAP

#: Dataset states the nearest-state search runs over at most (a uniform subsample of larger datasets, seeded): the
#: nearest of 100 000 states is as near as makes no difference here, at a cost of seconds.
MAX_DATASET_STATES = 100_000


@dataclass(frozen=True)
class PlanningDiagnostics:
    """Planning-time figures of a TAP model at N observations (means over the observations; see
    :func:`planning_diagnostics` for exactly what is compared).

    :param n_observations: N, the observations planned (each one decision)
    :param n_codes: K, the codebook size
    :param first_code_entropy: entropy (nats) of the prior's first code p(z_1 | s), the distribution the search draws
        its first B * E codes from
    :param first_code_entropy_fraction: ``first_code_entropy / ln K`` (1: uniform, 0: one code)
    :param top_code_probability: the probability of the prior's most likely first code
    :param ood_binding_rate: share of decisions whose executed plan has ``ln p(z | s)`` below the last step's
        threshold ``(H / L) ln(beta)`` with ``ood_weight > 0``: the penalty ``alpha (ln p - threshold)`` lowers its
        objective (0 when ``ood_weight`` is 0)
    :param ood_penalised_candidates: mean share of the last step's candidates below that threshold (0 when
        ``ood_weight`` is 0)
    :param ood_threshold: that threshold, ``(H / L) ln(beta)``
    :param plan_log_prob: mean ``ln p(z | s)`` of the executed plans under the prior
    :param ood_penalty: mean of ``alpha * min(ln p - threshold, 0)`` of the executed plans: the return units the
        penalty takes off them against an in-distribution plan (0 or negative)
    :param predicted_return: mean predicted return of the executed plans: the objective without its penalty, the
        discounted decoded rewards plus the bootstrap, de-normalised (dataset reward units, the termination penalty
        included)
    :param data_return: mean discounted return-to-go ``r_t + gamma V_t`` (the model's discount and termination penalty,
        the value column TAP trains on) of the dataset state nearest to each observation (None without dataset)
    :param dataset_return: the same over every dataset step (None without dataset)
    :param return_gap: ``predicted_return - data_return`` (None without dataset)
    :param first_action_distance: mean L2 distance, in the model's normalised action units (per dimension: (a - mean)
        / std of the dataset's actions), from the executed first action (decoded, clipped to the action space) to the
        action the dataset took at the state nearest to the observation (None without dataset)
    :param nearest_state_distance: mean L2 distance, in normalised observation units, from each observation to its
        nearest dataset state (how far from the data the states are; None without dataset)
    :param dataset_states: dataset states the nearest-state search ran over (None without dataset)
    """

    n_observations: int
    n_codes: int
    first_code_entropy: float
    first_code_entropy_fraction: float
    top_code_probability: float
    ood_binding_rate: float
    ood_penalised_candidates: float
    ood_threshold: float
    plan_log_prob: float
    ood_penalty: float
    predicted_return: float
    data_return: float | None = None
    dataset_return: float | None = None
    return_gap: float | None = None
    first_action_distance: float | None = None
    nearest_state_distance: float | None = None
    dataset_states: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dict."""
        return asdict(self)

    def lines(self) -> list[str]:
        """Human-readable lines of the figures (what ``sb3-tap evaluate`` prints under its flag)."""
        lines = [
            f"prior's first code: entropy {self.first_code_entropy:.2f} nats ({100 * self.first_code_entropy_fraction:.0f}% "
            f"of ln K = ln {self.n_codes}), top code p = {self.top_code_probability:.2f} (mean over "
            f"{self.n_observations} states)",
            f"OOD penalty binds on {100 * self.ood_binding_rate:.0f}% of decisions (executed plan's ln p "
            f"{self.plan_log_prob:.1f} against threshold {self.ood_threshold:.1f}; it costs {self.ood_penalty:.1f} on "
            f"average); {100 * self.ood_penalised_candidates:.0f}% of last-step candidates penalised",
        ]
        if self.data_return is None:
            lines.append(
                f"executed plan's predicted return {self.predicted_return:.1f} (no dataset here: no comparison with the "
                "data's return-to-go, no first-action distance)"
            )
            return lines
        lines.append(
            f"executed plan's predicted return {self.predicted_return:.1f} vs the data's discounted return-to-go "
            f"{self.data_return:.1f} at the nearest dataset states (gap {self.return_gap:+.1f}; {self.dataset_return:.1f} "
            "over all dataset steps)"
        )
        lines.append(
            f"first action {self.first_action_distance:.2f} (L2, normalised action units) from the dataset's action at the "
            f"nearest dataset state, {self.nearest_state_distance:.2f} away (normalised observation units; "
            f"{self.dataset_states} dataset states searched)"
        )
        return lines


def _plan_in_batches(model: TAP, observations: np.ndarray, deterministic: bool, batch_size: int) -> list[Plan]:
    """The model's plans (with their search records) for the observations, ``batch_size`` at a time; the policy's
    ``last_plan`` is left as it was (a caller's logging reads it)."""
    policy = model.policy
    saved = policy.last_plan, policy.last_planning_time
    try:
        plans = []
        for begin in range(0, len(observations), batch_size):
            batch = torch.as_tensor(observations[begin : begin + batch_size], device=policy.device)
            plans.append(policy.plan(batch, deterministic, record=True))
    finally:
        policy.last_plan, policy.last_planning_time = saved
    return plans


def _nearest(queries: torch.Tensor, states: torch.Tensor, chunk: int = 16_384) -> tuple[torch.Tensor, torch.Tensor]:
    """Distance to and index of the nearest of ``states`` (M, S) for every query (N, S), over chunks of states."""
    best = torch.full((len(queries),), math.inf)
    index = torch.zeros(len(queries), dtype=torch.long)
    for begin in range(0, len(states), chunk):
        # without the matmul shortcut: a state's distance to itself is then exactly 0
        distances = torch.cdist(queries, states[begin : begin + chunk], compute_mode="donot_use_mm_for_euclid_dist")
        distance, position = distances.min(dim=1)
        closer = distance < best
        best = torch.where(closer, distance, best)
        index = torch.where(closer, position + begin, index)
    return best, index


def dataset_returns_to_go(model: TAP, episodes: EpisodeData) -> np.ndarray:
    """Every dataset step's discounted return-to-go ``r_t + gamma V_t``, as TAP's training targets define it.

    The model's discount, termination penalty and ``terminal_reward``, and the data layer's values (no bootstrap after
    a truncation): the figure a perfect decoder would predict for the step's own continuation.

    :param model: the TAP model
    :param episodes: the dataset's episodes
    :return: (n_steps,) float64
    """
    rewards = apply_termination_penalty(
        episodes.rewards, episodes.terminations, episodes.episode_starts, model.termination_penalty, model.terminal_reward
    )
    values = discounted_returns_to_go(rewards, episodes.episode_starts, model.gamma)
    return rewards.astype(np.float64) + model.gamma * values.astype(np.float64)


def planning_diagnostics(
    model: TAP,
    observations: np.ndarray,
    episodes: EpisodeData | None = None,
    *,
    deterministic: bool = True,
    batch_size: int = 64,
    max_dataset_states: int = MAX_DATASET_STATES,
    seed: int = 0,
) -> PlanningDiagnostics:
    """Plan the observations with the model's planner and measure what it does (see :class:`PlanningDiagnostics`).

    Each observation is one decision: its executed plan is the plan the model makes for it (the evaluation's own with
    ``deterministic=True``, whose generators are seeded by ``planning_seed`` alone; with ``replan_every = k > 1`` the
    evaluation planned at every k-th state only, and the others are the plans it would have made there). With
    ``episodes`` the plans are compared with the data at the dataset state nearest to each observation (L2 in the
    model's normalised observation units, over at most ``max_dataset_states`` dataset states): its discounted
    return-to-go and its action.

    :param model: a trained TAP model
    :param observations: raw observations (N, S), e.g. states visited in evaluation or dataset states
    :param episodes: the dataset's episodes (:func:`sb3_tap.data.load_episodes`); None leaves out the comparisons
        with the data (``data_return``, ``return_gap``, ``first_action_distance``, ... are None)
    :param deterministic: plan with the deterministic stream (as the evaluation did, by default); False draws from the
        model's stochastic stream (other draws than the evaluation's)
    :param batch_size: observations planned at once
    :param max_dataset_states: dataset states searched for the nearest at most (a seeded uniform subsample beyond)
    :param seed: seed of that subsample
    :raises ValueError: for observations of another shape than (N, S) with N >= 1, or episodes of other dimensions
    """
    policy = model.policy
    observations = np.asarray(observations, dtype=np.float32)
    if observations.ndim != 2 or len(observations) < 1 or observations.shape[1] != policy.obs_dim:
        raise ValueError(f"expected observations of shape (N >= 1, {policy.obs_dim}), got shape {observations.shape}")
    if batch_size < 1 or max_dataset_states < 1:
        raise ValueError(f"batch_size and max_dataset_states must be >= 1, got {batch_size} and {max_dataset_states}")
    plans = _plan_in_batches(model, observations, deterministic, batch_size)
    records = [plan.record for plan in plans]
    assert all(record is not None for record in records)
    first_log_probs = torch.cat([r.first_code_log_probs.float().cpu() for r in records])  # type: ignore[union-attr]
    penalised = torch.cat([r.penalised_share.float().cpu() for r in records])  # type: ignore[union-attr]
    threshold = float(records[0].threshold)  # type: ignore[union-attr]
    log_prob = torch.cat([plan.log_prob.float().cpu() for plan in plans])
    predicted = torch.cat([plan.predicted_return.float().cpu() for plan in plans])
    first_actions = torch.cat([plan.trajectory[:, 0, policy.layout.action].float().cpu() for plan in plans])

    prior = torch.distributions.Categorical(logits=first_log_probs)
    n_codes = first_log_probs.shape[1]
    entropy = prior.entropy()
    alpha = float(policy.planning.ood_weight)
    penalising = alpha > 0
    binding = (log_prob < threshold) if penalising else torch.zeros_like(log_prob, dtype=torch.bool)
    figures: dict[str, Any] = dict(
        n_observations=len(observations),
        n_codes=n_codes,
        first_code_entropy=float(entropy.mean()),
        first_code_entropy_fraction=float(entropy.mean()) / math.log(n_codes) if n_codes > 1 else 0.0,
        top_code_probability=float(prior.probs.max(dim=1).values.mean()),
        ood_binding_rate=float(binding.float().mean()),
        ood_penalised_candidates=float(penalised.mean()) if penalising else 0.0,
        ood_threshold=threshold,
        plan_log_prob=float(log_prob.mean()),
        ood_penalty=float((alpha * (log_prob - threshold).clamp(max=0.0)).mean()) if penalising else 0.0,
        predicted_return=float(predicted.mean()),
    )
    if episodes is not None:
        figures.update(_data_figures(model, observations, first_actions, predicted, episodes, max_dataset_states, seed))
    return PlanningDiagnostics(**figures)


def _data_figures(
    model: TAP,
    observations: np.ndarray,
    first_actions: torch.Tensor,
    predicted: torch.Tensor,
    episodes: EpisodeData,
    max_dataset_states: int,
    seed: int,
) -> dict[str, Any]:
    """The comparisons with the data of :func:`planning_diagnostics`, at each observation's nearest dataset state."""
    policy = model.policy
    if episodes.observation_dim != policy.obs_dim or episodes.action_dim != policy.action_dim:
        raise ValueError(
            f"expected episodes of observation and action dimensions ({policy.obs_dim}, {policy.action_dim}) (the "
            f"model's), got ({episodes.observation_dim}, {episodes.action_dim})"
        )
    if episodes.n_steps < 1:
        raise ValueError("expected episodes with at least one step, got none")
    returns_to_go = dataset_returns_to_go(model, episodes)
    steps = np.arange(episodes.n_steps)
    if len(steps) > max_dataset_states:
        steps = np.sort(np.random.default_rng(seed).choice(len(steps), max_dataset_states, replace=False))
    obs_mean, obs_std = policy.obs_mean.float().cpu(), policy.obs_std.float().cpu()
    states = torch.as_tensor(episodes.observations[episodes.observation_rows()[steps]], dtype=torch.float32)
    queries = (torch.as_tensor(observations) - obs_mean) / obs_std
    distance, nearest = _nearest(queries, (states - obs_mean) / obs_std)
    nearest_steps = steps[nearest.numpy()]

    stats = policy.normalization()
    space = policy.action_space
    assert isinstance(space, spaces.Box)  # TAP acts in Box spaces only
    low = torch.as_tensor(space.low, dtype=torch.float32)
    high = torch.as_tensor(space.high, dtype=torch.float32)
    executed = torch.maximum(torch.minimum(first_actions, high), low)  # as predict clips what it executes
    action_std = torch.as_tensor(stats.action_std, dtype=torch.float32)
    data_actions = torch.as_tensor(episodes.actions[nearest_steps], dtype=torch.float32)
    # the distance of the normalised actions, (a - mean) / std: the mean cancels
    action_distance = ((executed - data_actions) / action_std).norm(dim=1)
    data_return = float(returns_to_go[nearest_steps].mean())
    return dict(
        data_return=data_return,
        dataset_return=float(returns_to_go.mean()),
        return_gap=float(predicted.mean()) - data_return,
        first_action_distance=float(action_distance.mean()),
        nearest_state_distance=float(distance.mean()),
        dataset_states=len(steps),
    )
