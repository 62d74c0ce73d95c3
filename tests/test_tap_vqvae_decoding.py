"""The VQ-VAE's incremental decoding API (what the planner uses) against its own ``decode``."""

from __future__ import annotations

import torch

from sb3_tap.common.transformer import TransformerConfig
from sb3_tap.tap.vqvae import TrajectoryVQVAE

OBS_DIM, ACT_DIM, LATENT_STEP, N_CODES = 4, 2, 3, 16


def make_vqvae() -> TrajectoryVQVAE:
    torch.manual_seed(0)
    vqvae = TrajectoryVQVAE(OBS_DIM, ACT_DIM, 12, LATENT_STEP, N_CODES, 8, TransformerConfig(2, 2, 16, 12, 0.0))
    with torch.no_grad():
        vqvae.quantizer.embedding.normal_()  # codes far apart, so that different codes decode differently
    return vqvae.eval()


def test_decode_step_code_by_code_with_a_cache_gives_decode_of_the_whole_sequence() -> None:
    vqvae = make_vqvae()
    observations = torch.randn(2, OBS_DIM)
    codes = torch.randint(N_CODES, (5, 4))
    rows_observation = torch.tensor([0, 1, 1, 0, 1])
    with torch.no_grad():
        expected = vqvae.decode(vqvae.quantizer.lookup(codes), observations[rows_observation])
        context = vqvae.decoding_context(observations)
        cache = vqvae.new_decoder_cache()
        steps = [vqvae.decode_step(codes[:, i : i + 1], context, rows_observation, cache) for i in range(codes.shape[1])]
        incremental = vqvae.features_to_steps(torch.cat(steps, dim=1), observations[rows_observation])
        whole = vqvae.features_to_steps(vqvae.decode_step(codes, context, rows_observation), observations[rows_observation])
    assert incremental.shape == (5, 4 * LATENT_STEP, vqvae.layout.token_dim)
    # the mixing layer is split into a code and a state term: the same sum, rounded differently
    torch.testing.assert_close(incremental, expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(whole, incremental, atol=1e-5, rtol=1e-5)


def test_objective_head_gives_the_denormalised_reward_value_and_flag_columns_of_the_full_head() -> None:
    vqvae = make_vqvae()
    layout = vqvae.layout
    mean, std = torch.linspace(-1, 1, layout.token_dim), torch.linspace(0.5, 2, layout.token_dim)
    features = torch.randn(3, LATENT_STEP, 16)
    with torch.no_grad():
        full = vqvae.head(features)
        columns = vqvae.objective_head(mean, std)(features)
    reward, value = layout.reward_column, layout.value_column
    torch.testing.assert_close(columns[..., 0], full[..., reward] * std[reward] + mean[reward])
    torch.testing.assert_close(columns[..., 1], full[..., value] * std[value] + mean[value])
    torch.testing.assert_close(columns[..., 2], torch.sigmoid(full[..., layout.flag_column]))


def test_features_to_steps_predicts_states_as_offsets_from_the_first_state() -> None:
    vqvae = make_vqvae()
    features, first = torch.randn(2, LATENT_STEP, 16), torch.randn(2, OBS_DIM)
    with torch.no_grad():
        steps = vqvae.features_to_steps(features, first)
        head = vqvae.head(features)
    torch.testing.assert_close(steps[..., vqvae.layout.observation], head[..., :OBS_DIM] + first[:, None])
    torch.testing.assert_close(steps[..., OBS_DIM:], head[..., OBS_DIM:])


def test_decode_tiles_each_mixed_code_over_its_steps_before_adding_positions() -> None:
    """decode is the paper's decoder exactly: mix([e_z, s1]) repeated L times, positions, transformer, head."""
    vqvae = make_vqvae()
    codes, first = torch.randn(2, 4, 8), torch.randn(2, OBS_DIM)
    with torch.no_grad():
        mixed = vqvae.mix(torch.cat([codes, first[:, None].expand(-1, 4, -1)], dim=-1))
        features = vqvae.decoder(mixed.repeat_interleave(LATENT_STEP, dim=1) + vqvae.decoder_pos[:, : 4 * LATENT_STEP])
        expected = vqvae.features_to_steps(features, first)
        decoded = vqvae.decode(codes, first)
    assert torch.equal(decoded, expected)
