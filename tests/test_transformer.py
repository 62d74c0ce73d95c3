"""The shared causal transformer: causality, key/value cache (append, reorder), attention paths, packing."""

from __future__ import annotations

import pytest
import torch

from sb3_tap.common import transformer as transformer_module
from sb3_tap.common.transformer import (
    CausalTransformer,
    PackedLinear,
    TransformerConfig,
    configure_adamw,
    pack_linears_for_cpu_inference,
)


def small_model(dtype: torch.dtype = torch.float32, block_size: int = 12) -> CausalTransformer:
    torch.manual_seed(0)
    config = TransformerConfig(n_layer=2, n_head=2, n_embd=16, block_size=block_size, dropout=0.0)
    return CausalTransformer(config).to(dtype).eval()


@torch.inference_mode()
def test_outputs_are_causal() -> None:
    model = small_model()
    x = torch.randn(3, 8, 16)
    changed = x.clone()
    changed[:, 5:] += torch.randn(3, 3, 16)  # not a constant shift, which the LayerNorms would remove
    assert torch.allclose(model(x)[:, :5], model(changed)[:, :5], atol=1e-6)
    assert not torch.allclose(model(x)[:, 5:], model(changed)[:, 5:], atol=1e-3)


@torch.inference_mode()
def test_incremental_decoding_with_cache_matches_full_forward() -> None:
    model = small_model()
    x = torch.randn(3, 9, 16)
    cache = model.new_cache()
    pieces = [model(x[:, :4], cache), model(x[:, 4:5], cache), model(x[:, 5:9], cache)]
    assert cache.length == 9
    assert torch.allclose(torch.cat(pieces, dim=1), model(x), atol=1e-5)


@torch.inference_mode()
def test_reorder_selects_and_repeats_sequences() -> None:
    model = small_model()
    x = torch.randn(3, 6, 16)
    cache = model.new_cache()
    model(x[:, :4], cache)
    index = torch.tensor([2, 2, 0])
    cache.reorder(index)
    assert cache.batch_size == 3
    assert torch.allclose(model(x[index, 4:], cache), model(x[index])[:, 4:], atol=1e-5)


def test_cache_misuse_is_refused() -> None:
    model = small_model(block_size=4)
    cache = model.new_cache()
    with torch.inference_mode():
        model(torch.randn(2, 3, 16), cache)
        with pytest.raises(ValueError, match="exceeds block_size=4"):
            model(torch.randn(2, 2, 16), cache)
    with pytest.raises(ValueError, match=r"expected features of shape \(batch, time, 16\)"):
        model(torch.randn(2, 3, 8))
    with pytest.raises(ValueError, match="divisible"):
        TransformerConfig(n_head=3, n_embd=16)


@pytest.mark.parametrize("grad", [False, True])
def test_fused_and_plain_attention_agree(grad: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    model = small_model()
    x = torch.randn(4, 10, 16)
    with torch.set_grad_enabled(grad):
        monkeypatch.setattr(transformer_module, "FUSED_MIN_KEYS", 0)
        monkeypatch.setattr(transformer_module, "FUSED_CPU_TRAINING", True)
        fused = model(x)
        monkeypatch.setattr(transformer_module, "FUSED_MIN_KEYS", 10**9)
        monkeypatch.setattr(transformer_module, "FUSED_CPU_TRAINING", False)
        plain = model(x)
    assert torch.allclose(fused, plain, atol=1e-5)


def test_training_gradients_flow_through_every_attention_path(monkeypatch: pytest.MonkeyPatch) -> None:
    model = small_model().train()
    x = torch.randn(4, 10, 16)
    grads = []
    for fused in (True, False):
        monkeypatch.setattr(transformer_module, "FUSED_CPU_TRAINING", fused)
        model.zero_grad()
        model(x).square().sum().backward()
        grads.append(model.blocks[0].attn.qkv.weight.grad.clone())
    assert grads[0].abs().sum() > 0
    assert torch.allclose(grads[0], grads[1], atol=1e-4)


@torch.inference_mode()
def test_packed_bf16_linears_match_plain_bf16() -> None:
    model = small_model(torch.bfloat16)
    x = torch.randn(3, 7, 16, dtype=torch.bfloat16)
    reference = model(x).float()
    packed = pack_linears_for_cpu_inference(model)
    if not any(isinstance(m, PackedLinear) for m in packed.modules()):
        pytest.skip("oneDNN packed linears are not available in this torch build")
    assert torch.allclose(packed(x).float(), reference, atol=0.05)


def test_adamw_decays_only_linear_weights() -> None:
    model = small_model()
    optimizer = configure_adamw(model, 1e-3, weight_decay=0.1)
    decayed = {id(p) for group in optimizer.param_groups if group["weight_decay"] > 0 for p in group["params"]}
    assert id(model.blocks[0].attn.qkv.weight) in decayed
    assert id(model.blocks[0].attn.qkv.bias) not in decayed
    assert id(model.ln_f.weight) not in decayed
    assert sum(len(g["params"]) for g in optimizer.param_groups) == len(list(model.parameters()))
