"""``mixed_precision`` on a device without native bfloat16: float32 throughout, exactly as ``mixed_precision=False``, with
a warning; and oneDNN's packed bfloat16 linears stay off there (oneDNN refuses them)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny_models import tiny_settings
from torch import nn

from sb3_tap.baselines.cql import CQL
from sb3_tap.common import precision, transformer
from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.tap import TAP

# TAP reaches its prior stage within the tests' 10 updates; CQL's BC warm start ends within them
SETTINGS = {TAP: tiny_settings(TAP, prior_start=6), CQL: tiny_settings(CQL, policy_bc_steps=2)}


@pytest.fixture
def emulated_bfloat16(monkeypatch: pytest.MonkeyPatch) -> None:
    """A CPU without native bfloat16, whatever this machine has."""
    monkeypatch.setattr(precision, "native_bfloat16", lambda device: False)


@pytest.mark.usefixtures("emulated_bfloat16")
@pytest.mark.parametrize("algorithm", [TAP, CQL])
def test_mixed_precision_without_native_bfloat16_trains_exactly_like_float32(
    algorithm: type[OfflineAlgorithm], tiny_dataset_id: str
) -> None:
    with pytest.warns(UserWarning, match="has no native bfloat16.*trains and plans in float32 here"):
        mixed = algorithm("MlpPolicy", tiny_dataset_id, mixed_precision=True, **SETTINGS[algorithm])
    assert mixed.mixed_precision and not mixed.uses_bfloat16  # the setting is kept (saved), float32 is used
    mixed.learn(10, log_interval=0)
    # built after the first has trained: construction seeds torch's global stream, which CQL's action samples draw from
    plain = algorithm("MlpPolicy", tiny_dataset_id, mixed_precision=False, **SETTINGS[algorithm])
    plain.learn(10, log_interval=0)
    for (name, a), b in zip(mixed.policy.state_dict().items(), plain.policy.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    observation = np.zeros(mixed.observation_space.shape, np.float32)
    np.testing.assert_array_equal(
        mixed.predict(observation, deterministic=True)[0], plain.predict(observation, deterministic=True)[0]
    )
    if isinstance(mixed, TAP):
        assert mixed.policy._bf16_modules is None  # planned with the float32 networks, no bfloat16 copies


def test_mixed_precision_with_native_bfloat16_uses_it(tiny_dataset_id: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(precision, "native_bfloat16", lambda device: True)
    model = TAP("MlpPolicy", tiny_dataset_id, mixed_precision=True, **SETTINGS[TAP])
    assert model.uses_bfloat16
    with model.autocast():
        assert torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16
    assert not TAP("MlpPolicy", tiny_dataset_id, **SETTINGS[TAP]).uses_bfloat16  # mixed_precision=False


def test_packed_linears_are_left_out_without_native_bfloat16(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transformer, "native_bfloat16", lambda device: False)
    module = nn.Sequential(nn.Linear(8, 8), nn.GELU(), nn.Linear(8, 4)).to(torch.bfloat16)
    packed = transformer.pack_linears_for_cpu_inference(module)
    assert [type(layer) for layer in packed] == [nn.Linear, nn.GELU, nn.Linear]  # a no-op, not oneDNN's refusal
    assert packed(torch.ones(2, 8, dtype=torch.bfloat16)).dtype == torch.bfloat16


def test_native_bfloat16_of_an_absent_cuda_device_is_false() -> None:
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert precision.native_bfloat16("cuda") is False
