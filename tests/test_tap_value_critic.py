"""TAP's expectile value critic: its transitions and updates, the planner's ``bootstrap="critic"`` objective, the
``"critic"`` planner (first codes ranked by Q(s, a_1)), adding a critic to a trained model, and the errors of settings
that cannot work."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_tap_training_options import RecordRates
from tiny_models import assert_batched_plans_match_single, random_tap_policy

from sb3_tap.common.expectile import expectile_loss, twin_q_loss
from sb3_tap.data import TrajectoryWindows, load_episodes
from sb3_tap.tap import TAP, TAPPolicy

OBS_DIM, ACT_DIM = 4, 2
TAP_POLICY_KWARGS = dict(n_layer=1, n_head=2, n_embd=32, code_dim=16, n_codes=16, dropout=0.0)
TINY_POLICY = {**TAP_POLICY_KWARGS, "sequence_length": 12}


def critic_policy(value_critic: bool = True, **planner_kwargs: Any) -> TAPPolicy:
    """A randomly initialised tiny policy (diverse decoded trajectories) with a critic whose values are far apart."""
    kwargs = {**TINY_POLICY, "value_critic": value_critic, "critic_net_arch": [16, 16]}
    policy = random_tap_policy(OBS_DIM, ACT_DIM, kwargs, **planner_kwargs)
    if policy.critic is not None:
        policy.critic.value_scale.fill_(50.0)
    return policy


def tiny_tap(dataset_id: str, **kwargs: Any) -> TAP:
    settings = dict(
        policy_kwargs={**TAP_POLICY_KWARGS, "critic_net_arch": [16, 16]},
        batch_size=32,
        horizon=6,
        beam_width=4,
        expansion=2,
        seed=0,
        termination_penalty=-100.0,
    )
    settings.update(kwargs)
    return TAP("MlpPolicy", dataset=dataset_id, sequence_length=12, **settings)


# -- the planner's objective -----------------------------------------------------------------------------------------


def test_critic_bootstrap_objective_matches_hand_computation() -> None:
    policy = critic_policy(bootstrap="critic", discount=0.9)
    observations = torch.randn(3, OBS_DIM)
    plan = policy.plan(observations, deterministic=True)
    assert policy.critic is not None
    observation_columns = policy.layout.observation
    rewards, flags = plan.trajectory[..., policy.layout.reward_column], plan.trajectory[..., -1]
    horizon = plan.trajectory.shape[1]
    for env in range(3):
        expected, alive = 0.0, 1.0
        for i in range(horizon - 1):  # every planned reward but the last step's ...
            alive *= float(flags[env, i] < 0.5)
            expected += 0.9**i * float(rewards[env, i]) * alive
        alive *= float(flags[env, -1] < 0.5)
        # ... then the critic's V at the last decoded state, normalised as the critic was trained
        state = (plan.trajectory[env, -1, observation_columns] - policy.token_mean[observation_columns]) / (
            policy.token_std[observation_columns]
        )
        with torch.no_grad():
            expected += 0.9 ** (horizon - 1) * float(policy.critic.value(state[None])[0]) * alive
        assert plan.predicted_return[env].item() == pytest.approx(expected, rel=1e-4, abs=1e-3)


def test_critic_bootstrap_changes_which_plan_wins() -> None:
    observations = torch.randn(4, OBS_DIM)
    decoded = critic_policy(bootstrap="decoded").plan(observations, deterministic=True)
    critic = critic_policy(bootstrap="critic").plan(observations, deterministic=True)
    assert not torch.equal(decoded.codes, critic.codes)


@pytest.mark.parametrize("use_cache", [True, False])
def test_critic_bootstrap_batched_cached_and_single_plans_agree(use_cache: bool) -> None:
    policy = critic_policy(bootstrap="critic", use_cache=use_cache)
    observations = torch.randn(3, OBS_DIM)
    batched = policy.plan(observations, deterministic=True)
    reference = critic_policy(bootstrap="critic", use_cache=True).plan(observations, deterministic=True)
    assert torch.equal(batched.codes, reference.codes)
    torch.testing.assert_close(batched.objective, reference.objective, atol=1e-3, rtol=1e-5)
    for i in range(3):
        single = policy.plan(observations[i : i + 1], deterministic=True)
        assert torch.equal(single.codes[0], batched.codes[i])


def test_decoded_bootstrap_plans_as_a_model_without_critic() -> None:
    """The critic is built after the VQ-VAE and the prior: same initial weights, and the decoded objective ignores it."""
    observations = torch.randn(3, OBS_DIM)
    with_critic = critic_policy(value_critic=True).plan(observations, deterministic=True)
    without = critic_policy(value_critic=False).plan(observations, deterministic=True)
    assert torch.equal(with_critic.codes, without.codes)
    torch.testing.assert_close(with_critic.objective, without.objective, rtol=0, atol=0)


# -- first_action_advantage: the critic's advantage of the executed action in the beam's objective --------------------


def normalized(policy: TAPPolicy, values: torch.Tensor, columns: slice) -> torch.Tensor:
    return (values - policy.token_mean[columns]) / policy.token_std[columns]


@pytest.mark.parametrize(
    "planner_kwargs",
    [{}, {"deduplicate": False}, {"planner": "prior", "n_samples": 16}, {"first_action_average": 3}],
)
def test_first_action_advantage_adds_w_times_the_critics_advantage_to_the_objective(
    planner_kwargs: dict[str, Any],
) -> None:
    policy = critic_policy(first_action_advantage=7.0, ood_weight=3.0, prob_threshold=0.3, **planner_kwargs)
    assert policy.critic is not None
    observations = torch.randn(3, OBS_DIM)
    plan = policy.plan(observations, deterministic=True)
    state = policy.normalize_observation(observations)
    action = normalized(policy, plan.trajectory[:, 0, policy.layout.action], policy.layout.action)
    if planner_kwargs.get("first_action_average", 1) > 1:  # the executed action is a mean: decode the plan's own code
        with torch.no_grad():
            steps = policy.vqvae.decode(policy.vqvae.quantizer.embedding[plan.codes[:, :1]], state)
        action = steps[:, 0, policy.layout.action]
    with torch.no_grad():
        advantage = policy.critic.action_value(state, action) - policy.critic.value(state)
    n_codes = plan.codes.shape[1]
    penalty = 3.0 * torch.minimum(plan.log_prob, torch.full((3,), n_codes * math.log(0.3)))
    torch.testing.assert_close(plan.objective, plan.predicted_return + penalty + 7.0 * advantage, atol=1e-3, rtol=1e-5)


def test_first_action_advantage_changes_which_plan_wins() -> None:
    observations = torch.randn(6, OBS_DIM)
    paper = critic_policy().plan(observations, deterministic=True)
    weighted = critic_policy(first_action_advantage=1e3).plan(observations, deterministic=True)
    assert not torch.equal(paper.codes[:, 0], weighted.codes[:, 0])


@pytest.mark.parametrize("use_cache", [True, False])
def test_first_action_advantage_batched_cached_and_single_plans_agree(use_cache: bool) -> None:
    policy = critic_policy(first_action_advantage=20.0, use_cache=use_cache)
    observations = torch.randn(3, OBS_DIM)
    batched = policy.plan(observations, deterministic=True)
    reference = critic_policy(first_action_advantage=20.0, use_cache=not use_cache).plan(observations, deterministic=True)
    assert torch.equal(batched.codes, reference.codes)
    torch.testing.assert_close(batched.objective, reference.objective, atol=1e-3, rtol=1e-5)
    for i in range(3):
        assert torch.equal(policy.plan(observations[i : i + 1], deterministic=True).codes[0], batched.codes[i])


# -- the "critic" planner: first codes ranked by Q(s, a_1) ----------------------------------------------------------------


def hand_first_code_scores(policy: TAPPolicy, observation: torch.Tensor, alpha: float, threshold: float) -> torch.Tensor:
    """Q(s, a_1) + alpha * min(ln p(z_1 | s), threshold) of every code (K,), each code decoded on its own."""
    assert policy.critic is not None
    normalized = policy.normalize_observation(observation[None].float())
    codes = torch.arange(policy.prior.n_codes)[:, None]
    with torch.no_grad():
        log_p = torch.log_softmax(policy.prior.logits(normalized, None)[0, -1].float(), dim=-1)
        steps = policy.vqvae.decode(policy.vqvae.quantizer.embedding[codes], normalized.expand(len(codes), -1))
        action = steps[:, 0, policy.layout.action]
        q_value = policy.critic.action_value(normalized.expand(len(codes), -1), action)
    return q_value + alpha * log_p.clamp(max=threshold)


@pytest.mark.parametrize(
    ("ood_weight", "rule", "threshold"),
    [(0.0, "cumulative", math.log(0.05)), (500.0, "cumulative", math.log(0.05)), (3.0, "none", 0.0)],
)
def test_critic_planner_picks_the_best_first_code_by_q_and_penalty(ood_weight: float, rule: str, threshold: float) -> None:
    # n_samples = K without replacement: every code is a candidate, so the plan's code is the argmax over all of them
    policy = critic_policy(planner="critic", n_samples=16, without_replacement=True, ood_weight=ood_weight, ood_threshold=rule)
    observations = torch.randn(3, OBS_DIM)
    plan = policy.plan(observations, deterministic=True)
    assert plan.codes.shape == (3, 1)
    assert plan.trajectory.shape == (3, policy.vqvae.latent_step, policy.layout.token_dim)
    for env in range(3):
        scores = hand_first_code_scores(policy, observations[env], ood_weight, threshold)
        assert int(plan.codes[env, 0]) == int(scores.argmax())
        assert plan.objective[env].item() == pytest.approx(float(scores.max()), rel=1e-4, abs=1e-3)


def test_critic_planner_and_the_beam_choose_different_first_codes() -> None:
    observations = torch.randn(6, OBS_DIM)
    beam = critic_policy().plan(observations, deterministic=True)
    critic = critic_policy(planner="critic", n_samples=64, ood_weight=0.0).plan(observations, deterministic=True)
    assert not torch.equal(beam.codes[:, 0], critic.codes[:, 0])


def test_critic_planner_batched_and_single_plans_agree() -> None:
    assert_batched_plans_match_single(critic_policy(planner="critic", n_samples=64), torch.randn(3, OBS_DIM))


def test_critic_planning_settings_survive_save_and_load(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True, planner="critic", n_samples=32, ood_threshold="none")
    observation = np.zeros((3, OBS_DIM), dtype=np.float32)
    planned, _ = model.predict(observation, deterministic=True)
    model.save(tmp_path / "critic_planner")
    loaded = TAP.load(tmp_path / "critic_planner")
    assert loaded.planning == model.planning
    np.testing.assert_array_equal(loaded.predict(observation, deterministic=True)[0], planned)
    loaded.set_planning(planner="beam", ood_threshold="cumulative", first_action_advantage=4.0)
    loaded.save(tmp_path / "advantage")
    assert TAP.load(tmp_path / "advantage").planning.first_action_advantage == 4.0


def test_critic_planner_executes_its_plan_of_l_steps_with_replan_every(tiny_dataset_id: str) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True, planner="critic", n_samples=32, replan_every=3)
    observation = np.zeros((2, OBS_DIM), dtype=np.float32)
    action, state = model.predict(observation, deterministic=True)
    space = model.action_space
    assert state is not None and state[0].shape == (2, 3, *space.shape)
    planned = state[0].copy()
    for step in (1, 2):  # the plan's next actions, whatever the new observations
        action, state = model.predict(observation + step, state=state, deterministic=True)
        np.testing.assert_allclose(action, np.clip(planned[:, step], space.low, space.high), rtol=1e-6)
    _, state = model.predict(observation + 3, state=state, deterministic=True)  # its 3 steps are done: a new plan
    assert not np.array_equal(state[0], planned)


# -- training ------------------------------------------------------------------------------------------------------------


def test_critic_transitions_hold_the_windows_rewards_in_the_token_normalisation(tiny_dataset_id: str) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True)
    model._training_sampler()
    sampler, critic = model._critic_sampler, model.policy.critic
    assert sampler is not None and critic is not None
    episodes = load_episodes(tiny_dataset_id)
    windows = TrajectoryWindows(episodes, 12, 3, model.discount, -100.0)
    stats = model.policy.normalization()
    assert float(critic.value_scale) == pytest.approx(float(stats.value_std))
    arrays = {name: array.cpu().numpy() for name, array in sampler.arrays.items()}
    np.testing.assert_allclose(arrays["rewards"] * float(critic.value_scale), windows.rewards, rtol=1e-5, atol=1e-4)
    assert arrays["rewards"].min() * float(critic.value_scale) < -90  # the termination penalty is in
    assert arrays["terminations"].sum() == episodes.terminations.sum() > 0  # true terminations only
    rows = episodes.observation_rows()
    np.testing.assert_allclose(arrays["observations"], stats.normalize_observation(episodes.observations[rows]), atol=1e-5)
    np.testing.assert_allclose(
        arrays["next_observations"], stats.normalize_observation(episodes.observations[rows + 1]), atol=1e-5
    )
    np.testing.assert_allclose(arrays["actions"], stats.normalize_action(episodes.actions), atol=1e-5)


def test_critic_update_takes_iqls_value_and_q_losses(tiny_dataset_id: str, monkeypatch: pytest.MonkeyPatch) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True, critic_updates=1, critic_expectile=0.8, discount=0.95)
    model._training_sampler()
    assert model._critic_sampler is not None and model.policy.critic is not None
    critic = model.policy.critic
    batch = model._critic_sampler.sample(64, torch.Generator().manual_seed(1))
    monkeypatch.setattr(model._critic_sampler, "sample", lambda *args, **kwargs: batch)
    with torch.no_grad():
        target_q = critic.q_target.min_q(batch["observations"], batch["actions"])
        value_loss = expectile_loss(target_q - critic.v(batch["observations"]), 0.8)
        q_before = critic.q(batch["observations"], batch["actions"])
        target_before = [p.clone() for p in critic.q_target.parameters()]
    metrics = model._critic_step()
    torch.testing.assert_close(metrics["train/critic_value_loss"], value_loss)
    with torch.no_grad():  # the Q loss was taken with the updated V at s' (the V step came first), before Q's own step
        next_value = critic.v(batch["next_observations"])
        target = batch["rewards"] + 0.95 * (1 - batch["terminations"]) * next_value
    q_loss = float(metrics["train/critic_q_loss"])
    assert q_loss == pytest.approx(float(twin_q_loss(q_before, target)), rel=1e-5)
    # the target networks moved by Polyak averaging towards the updated Q
    for before, after, online in zip(target_before, critic.q_target.parameters(), critic.q.parameters(), strict=True):
        torch.testing.assert_close(after, 0.995 * before + 0.005 * online)
    assert twin_q_loss(critic.q(batch["observations"], batch["actions"]), target) < q_loss  # one Adam step helped


def test_training_with_a_critic_lowers_its_losses(tiny_dataset_id: str) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True, prior_start=10)
    first = model.train_value_critic(1)  # before any learn: builds the transitions and fits the normalisation
    later = model.train_value_critic(200)
    assert later["train/critic_q_loss"] < first["train/critic_q_loss"]
    model.learn(20, log_interval=0, reset_num_timesteps=False)  # both stages, each update with its critic updates
    assert model.in_prior_stage


def test_add_value_critic_keeps_decoded_plans_and_saves_the_critic(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_tap(tiny_dataset_id, prior_start=5)
    model.learn(10, log_interval=0)
    observations = model._episodes.observations[:3].astype(np.float32)
    before, _ = model.predict(observations, deterministic=True)
    model.add_value_critic(net_arch=[16, 16])
    model.train_value_critic(20)
    after, _ = model.predict(observations, deterministic=True)
    np.testing.assert_array_equal(before, after)
    model.set_planning(bootstrap="critic")
    with_critic, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "tap.zip")
    loaded = TAP.load(tmp_path / "tap.zip")
    assert loaded.value_critic and loaded.planning.bootstrap == "critic" and loaded.policy.critic_net_arch == [16, 16]
    assert model.policy.critic is not None and loaded.policy.critic is not None
    for (name, a), b in zip(model.policy.critic.state_dict().items(), loaded.policy.critic.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], with_critic)
    with pytest.raises(ValueError, match="already has a value critic"):
        loaded.add_value_critic()


# -- advantage-weighted prior training --------------------------------------------------------------------------------


def test_prior_loss_weights_average_the_sequences_cross_entropies() -> None:
    policy = critic_policy()
    observations, codes = torch.randn(3, OBS_DIM), torch.randint(0, 16, (3, 4))
    with torch.no_grad():
        plain = policy.prior.loss(observations, codes)
        torch.testing.assert_close(policy.prior.loss(observations, codes, torch.full((3,), 7.0)), plain)
        alone = [policy.prior.loss(observations[i : i + 1], codes[i : i + 1]) for i in range(3)]
        weighted = policy.prior.loss(observations, codes, torch.tensor([3.0, 1.0, 0.0]))
    torch.testing.assert_close(weighted, (3 * alone[0] + alone[1]) / 4)


def test_prior_weights_are_the_clipped_exponential_of_each_windows_n_step_advantage(tiny_dataset_id: str) -> None:
    model = tiny_tap(
        tiny_dataset_id, value_critic=True, discount=0.9, prior_advantage_temperature=2.0, prior_advantage_max_weight=2.0
    )
    model.train_value_critic(30)  # a critic whose values differ between states
    critic, codes = model.policy.critic, model._encode_dataset()
    assert critic is not None
    weights = codes.arrays["loss_weights"].cpu().numpy()
    episodes = load_episodes(tiny_dataset_id)
    windows = TrajectoryWindows(episodes, 12, 3, 0.9, -100.0)
    stats, scale = model.policy.normalization(), float(critic.value_scale)
    rows = episodes.observation_rows()

    def value(observation: np.ndarray) -> float:
        with torch.no_grad():
            return float(critic.value(torch.as_tensor(stats.normalize_observation(observation[None]))))

    ends = episodes.episode_starts[1:] - 1
    truncated_ends = [int(end) for end in ends if not episodes.terminations[end]]
    assert truncated_ends  # windows that end where a truncated episode ends bootstrap from its final state
    checked = (0, 5, len(windows) - 1, *np.flatnonzero(episodes.terminations)[:2], *truncated_ends[:2])
    for i in (*checked, *(end - 3 for end in truncated_ends[:2])):
        end = episodes.episode_starts[np.searchsorted(episodes.episode_starts, i, side="right")]
        steps = min(12, end - i)
        after = 0.0 if episodes.terminations[i + steps - 1] else value(episodes.observations[rows[i + steps - 1] + 1])
        segment = sum(0.9**j * windows.rewards[i + j] for j in range(steps)) + 0.9**steps * after
        advantage = (segment - value(episodes.observations[rows[i]])) / scale
        assert weights[i] == pytest.approx(min(math.exp(2.0 * advantage), 2.0), rel=1e-3)
    assert weights.max() == pytest.approx(2.0) and weights.min() < 1.0  # the clip binds, and some windows weigh less


def test_prior_trains_on_weighted_windows_and_the_setting_survives_save_and_load(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True, prior_start=5, prior_advantage_temperature=1.0)
    model.learn(10, log_interval=0)
    assert model._code_sampler is not None and "loss_weights" in model._code_sampler.arrays
    batch = model._code_sampler.sample(32, torch.Generator().manual_seed(0))
    prior, weights = model.policy.prior, batch["loss_weights"]
    with torch.no_grad():
        weighted = prior.loss(batch["observations"], batch["codes"], weights)
        plain = prior.loss(batch["observations"], batch["codes"])
    metrics = model._prior_step(batch)  # the step's loss is the weighted one
    assert float(metrics["train/prior_loss"]) == pytest.approx(float(weighted), rel=1e-5)
    assert float(weighted) != pytest.approx(float(plain), rel=1e-3)
    ess = float(weights.sum() ** 2 / (len(weights) * weights.square().sum()))
    assert float(metrics["train/prior_weight_ess"]) == pytest.approx(ess) and ess < 1.0
    model.save(tmp_path / "tap.zip")
    loaded = TAP.load(tmp_path / "tap.zip")
    assert loaded.prior_advantage_temperature == 1.0 and loaded.prior_advantage_max_weight == 100.0
    # the paper's maximum likelihood (the default) takes no weights
    plain = tiny_tap(tiny_dataset_id, value_critic=True, prior_start=5)
    plain.learn(6, log_interval=0)
    assert plain._code_sampler is not None and "loss_weights" not in plain._code_sampler.arrays


def test_reset_prior_retrains_only_the_prior_stage_on_the_same_vqvae(tiny_dataset_id: str) -> None:
    model = tiny_tap(tiny_dataset_id, value_critic=True, prior_start=5, learning_rate_schedule="cosine", warmup=2)
    with pytest.raises(ValueError, match="reset_prior retrains the prior stage: expected a model trained up to"):
        model.reset_prior()  # nothing trained yet
    first = RecordRates()
    model.learn(10, log_interval=0, callback=first)
    vqvae = {name: p.clone() for name, p in model.policy.vqvae.state_dict().items()}
    trained = [p.clone() for p in model.policy.prior.parameters()]
    model.reset_prior()
    assert model.num_timesteps == 5 and model._code_sampler is None
    fresh = [p.clone() for p in model.policy.prior.parameters()]
    assert not all(torch.equal(a, b) for a, b in zip(trained, fresh, strict=True))
    assert {id(p) for group in model.policy.prior_optimizer.param_groups for p in group["params"]} == {
        id(p) for p in model.policy.prior.parameters()
    }
    with pytest.raises(ValueError, match="prior_advantage_temperature must be a finite number >= 0, got -1"):
        model.reset_prior(prior_advantage_temperature=-1)
    model.reset_prior(prior_advantage_temperature=1.0)  # e.g. the same stage again, advantage-weighted
    again = RecordRates()
    model.learn(5, log_interval=0, reset_num_timesteps=False, callback=again)
    assert again.rates == pytest.approx(first.rates[5:])  # the prior stage's own warm-up and cosine, once more
    assert model.num_timesteps == 10 and model._code_sampler is not None and "loss_weights" in model._code_sampler.arrays
    assert not all(torch.equal(a, b) for a, b in zip(fresh, model.policy.prior.parameters(), strict=True))
    for name, p in model.policy.vqvae.state_dict().items():
        torch.testing.assert_close(p, vqvae[name], rtol=0, atol=0, msg=name)


def test_prior_weighting_without_a_critic_is_refused(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_tap(tiny_dataset_id, prior_start=5)
    model.learn(6, log_interval=0)
    with pytest.raises(
        ValueError, match=r"prior_advantage_temperature=2.0 weights the prior's windows .* expected value_critic=True"
    ):
        model.reset_prior(prior_advantage_temperature=2.0)
    assert model.num_timesteps == 6 and model.prior_advantage_temperature == 0.0  # nothing changed
    model.save(tmp_path / "tap.zip")
    loaded = TAP.load(tmp_path / "tap.zip", dataset=tiny_dataset_id, prior_advantage_temperature=2.0)
    with pytest.raises(ValueError, match="expected a model with a value critic, got none"):
        loaded.learn(2, log_interval=0, reset_num_timesteps=False)


# -- errors --------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (dict(bootstrap="critic"), "bootstrap='critic' plans with the value critic: expected value_critic=True"),
        (dict(planner="critic"), "planner='critic' plans with the value critic: expected value_critic=True"),
        (
            dict(value_critic=True, planner="critic", bootstrap="critic"),
            "planner='critic' scores first codes by Q\\(s, a_1\\) and has no bootstrap: expected bootstrap='decoded'",
        ),
        (
            dict(value_critic=True, planner="critic", replan_every=4),
            r"replan_every must be an integer in \[1, plan length=3\]",
        ),
        (dict(first_action_advantage=10.0), "first_action_advantage=10.0 plans with the value critic: expected value_critic"),
        (
            dict(value_critic=True, first_action_advantage=-1.0),
            r"first_action_advantage must be a finite number >= 0 \(a weight\), got -1.0",
        ),
        (
            dict(value_critic=True, planner="critic", first_action_advantage=5.0),
            "planner='critic' ranks first codes by Q\\(s, a_1\\) already: expected first_action_advantage=0",
        ),
        (dict(value_critic=True, first_action_advantage="0.5"), "first_action_advantage must be"),
        (dict(first_action_advantage=True), "first_action_advantage must be"),
        (
            dict(ood_threshold="none", ood_weight=float("inf")),
            "ood_threshold='none' weighs every log-probability.*expected a finite ood_weight with it, got inf",
        ),
        (dict(bootstrap="value"), r"bootstrap must be one of \('decoded', 'critic'\), got 'value'"),
        (dict(value_critic="yes"), "value_critic must be True or False, got 'yes'"),
        (dict(value_critic=True, critic_expectile=1.0), r"critic_expectile must be a number in \(0, 1\), got 1.0"),
        (dict(value_critic=True, critic_updates=0), "critic_updates must be an integer >= 1, got 0"),
        (dict(value_critic=True, critic_batch_size=2.5), "critic_batch_size must be an integer >= 1, got 2.5"),
        (dict(value_critic=True, critic_learning_rate=0), "critic_learning_rate must be a finite number > 0, got 0"),
        (
            dict(prior_advantage_temperature=3.0),
            "prior_advantage_temperature=3.0 weights the prior's windows by the value critic's advantage: expected "
            "value_critic=True with it, got value_critic=False",
        ),
        (
            dict(value_critic=True, prior_advantage_temperature=-1.0),
            "prior_advantage_temperature must be a finite number >= 0, got -1.0",
        ),
        (
            dict(value_critic=True, prior_advantage_temperature=float("inf")),
            "prior_advantage_temperature must be a finite number >= 0, got inf",
        ),
        (
            dict(value_critic=True, prior_advantage_max_weight=0.5),
            "prior_advantage_max_weight must be a finite number >= 1, got 0.5",
        ),
        (
            dict(value_critic=True, policy_kwargs={**TAP_POLICY_KWARGS, "critic_net_arch": [16, 0]}),
            r"critic_net_arch must be a list of positive layer sizes, got \[16, 0\]",
        ),
    ],
)
def test_bad_critic_settings_are_rejected(tiny_dataset_id: str, settings: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        tiny_tap(tiny_dataset_id, **settings)


def test_critic_planning_without_a_critic_is_refused_and_nothing_changes(tiny_dataset_id: str) -> None:
    model = tiny_tap(tiny_dataset_id)
    for change, name in (
        (dict(bootstrap="critic"), "bootstrap='critic'"),
        (dict(planner="critic"), "planner='critic'"),
        (dict(first_action_advantage=2.0), "first_action_advantage=2.0"),
    ):
        with pytest.raises(ValueError, match=f"{name} plans with the value critic, but this model has none"):
            model.set_planning(**change)
    assert (model.planning.bootstrap, model.planning.planner, model.planning.first_action_advantage) == (
        "decoded",
        "beam",
        0.0,
    )
    with pytest.raises(ValueError, match="this model has no value critic"):
        model.train_value_critic(1)
    with pytest.raises(ValueError, match="n_updates must be an integer >= 1, got 0"):
        model.train_value_critic(0)
