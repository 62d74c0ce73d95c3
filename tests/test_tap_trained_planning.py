"""The de-duplicated planner on trained weights: the committed benchmark model (``benchmarks/models/``).

A trained prior is peaked, so the search draws the same (parent, code) pair many times (random weights, as in
``test_tap_planning.py``, repeat far fewer): computing each once must give the search that computes every copy.
``SB3_TAP_BENCHMARK_MODEL=path.zip`` runs the tests on another trained TAP model file (JSON format).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from sb3_tap.tap import TAP, TAPPolicy

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "benchmarks" / "models" / "tap_hopper_medium_cpu.zip"
MODEL = Path(os.environ.get("SB3_TAP_BENCHMARK_MODEL", DEFAULT_MODEL))

pytestmark = pytest.mark.skipif(
    not MODEL.is_file(),
    reason=f"no trained benchmark model at {MODEL}: these tests need trained weights; `python benchmarks/export_model.py "
    "RUN_DIR` makes the file from a trained hopper-medium run (or set SB3_TAP_BENCHMARK_MODEL to another TAP model zip)",
)


@pytest.fixture(scope="module")
def trained_policy() -> Iterator[TAPPolicy]:
    yield TAP.load(MODEL, device="cpu").policy.eval()


def observations_near_the_data(policy: TAPPolicy, n: int, seed: int = 0) -> torch.Tensor:
    """``n`` observations around the training data's mean (half a standard deviation of spread)."""
    rng = np.random.default_rng(seed)
    mean, std = policy.obs_mean.numpy(), policy.obs_std.numpy()
    return torch.as_tensor(mean + 0.5 * std * rng.normal(size=(n, len(mean))), dtype=torch.float32)


@pytest.mark.parametrize("use_cache", [True, False], ids=["cached", "uncached"])
@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_deduplicated_search_on_trained_weights_is_the_search_with_every_copy(
    trained_policy: TAPPolicy, use_cache: bool, n_envs: int, precision: str
) -> None:
    """Same codes, first actions and objectives (to float tolerance) with and without de-duplication.

    bf16 (the benchmark's headline setting) too: each row's numbers do not depend on how many rows a batch holds
    (measured here: identical plans on 20 observations); a CPU whose kernels made them depend could flip near-ties.
    """
    policy, saved, saved_precision = trained_policy, trained_policy.planning, trained_policy.mixed_precision
    observations = observations_near_the_data(policy, n_envs)
    plans = {}
    try:
        policy.mixed_precision = precision == "bf16"
        for deduplicate in (True, False):
            policy.planning = dataclasses.replace(saved, deduplicate=deduplicate, use_cache=use_cache)
            plans[deduplicate] = policy.plan(observations, deterministic=True)
    finally:
        policy.planning, policy.mixed_precision = saved, saved_precision
    deduplicated, every_copy = plans[True], plans[False]
    assert torch.equal(deduplicated.codes, every_copy.codes)
    actions = slice(policy.obs_dim, policy.obs_dim + policy.action_dim)
    torch.testing.assert_close(
        deduplicated.trajectory[:, 0, actions], every_copy.trajectory[:, 0, actions], atol=1e-4, rtol=1e-4
    )
    torch.testing.assert_close(deduplicated.objective, every_copy.objective, atol=1e-3, rtol=1e-5)
    torch.testing.assert_close(deduplicated.log_prob, every_copy.log_prob, atol=1e-4, rtol=1e-5)
    assert all(distinct == total for distinct, total in every_copy.candidates)
    # the trained prior repeats draws: at least the first step's B * E draws from one distribution per env
    assert all(distinct <= total for distinct, total in deduplicated.candidates)
    assert deduplicated.candidates[0][0] < deduplicated.candidates[0][1]
