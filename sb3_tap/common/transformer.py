"""A small GPT-style causal transformer with a key/value cache.

One block serves every sequence model of the package: TAP's encoder, decoder and prior, and the Trajectory-Transformer
baseline. Embeddings and output heads belong to the callers (their token layouts differ); this module only maps
``(batch, time, width)`` features to features of the same shape, causally.

The cache makes incremental decoding exact: because attention is causal, appending tokens never changes the outputs of
earlier positions, so a planner can feed only the new tokens and attend to the cached keys/values of the old ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class TransformerConfig:
    """Sizes of a :class:`CausalTransformer`.

    :param n_layer: number of blocks
    :param n_head: attention heads per block
    :param n_embd: feature width (must be divisible by ``n_head``)
    :param block_size: the longest sequence the model (and its cache) will see
    :param dropout: dropout probability on attention weights, residual branches and MLP
    """

    n_layer: int = 4
    n_head: int = 4
    n_embd: int = 512
    block_size: int = 24
    dropout: float = 0.1

    def __post_init__(self) -> None:
        if self.n_embd % self.n_head != 0:
            raise ValueError(f"n_embd must be divisible by n_head, got n_embd={self.n_embd}, n_head={self.n_head}")
        if min(self.n_layer, self.n_head, self.n_embd, self.block_size) < 1:
            raise ValueError(f"transformer sizes must be positive, got {self}")


class KVCache:
    """Keys and values of every layer for a batch of sequences.

    Each layer's keys/values are one contiguous ``(batch, heads, length, head_dim)`` tensor, grown by concatenation:
    a beam search reorders the cache after every step, and a contiguous gather along the batch axis is several times
    cheaper than gathering from a strided, preallocated buffer (measured, benchmarks/NOTES.md).

    :param n_layer: number of layers to cache
    :param max_length: capacity in positions
    """

    def __init__(self, n_layer: int, max_length: int) -> None:
        self.keys: list[torch.Tensor | None] = [None] * n_layer
        self.values: list[torch.Tensor | None] = [None] * n_layer
        self.length = 0
        self.max_length = max_length

    def append(self, layer: int, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Store the new keys/values of ``layer`` after the cached ones; return all keys/values so far."""
        if self.length + k.shape[2] > self.max_length:
            raise ValueError(
                f"KV cache overflow: {self.length + k.shape[2]} positions requested, capacity is {self.max_length}"
            )
        past_k, past_v = self.keys[layer], self.values[layer]
        if past_k is not None and past_v is not None:
            k, v = torch.cat([past_k, k], dim=2), torch.cat([past_v, v], dim=2)
        self.keys[layer], self.values[layer] = k, v
        return k, v

    def advance(self, n_tokens: int) -> None:
        """Mark ``n_tokens`` more positions as filled (called once per forward, after every layer appended)."""
        self.length += n_tokens

    def reorder(self, index: torch.Tensor) -> None:
        """Select (and repeat) sequences along the batch axis, e.g. when a beam search keeps its top candidates.

        The batch size may change (``len(index)`` sequences afterwards).
        """
        self.keys = [None if k is None else k.index_select(0, index) for k in self.keys]
        self.values = [None if v is None else v.index_select(0, index) for v in self.values]


def _attention(
    q: torch.Tensor,
    k: torch.Tensor,
    v: torch.Tensor,
    dropout: float,
    is_causal: bool = False,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Scaled dot-product attention; ``mask`` is True where attention is allowed.

    On CUDA, and for float32 inference on CPU, this is the fused ``scaled_dot_product_attention``. On CPU the
    sequences here are short (a few dozen positions at most) and the batch of (sequence, head) pairs is large; there,
    when training (the fused backward is ~10x slower) or in bfloat16 (the fused kernel is ~2x slower for multi-token
    queries), three plain batched matmuls are faster, and faster than SDPA's own math backend (extra casts and copies);
    measured in benchmarks/NOTES.md.
    """
    if q.device.type != "cpu" or (not torch.is_grad_enabled() and q.dtype == torch.float32):
        return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout, is_causal=is_causal)
    scores = (q @ k.transpose(-2, -1)) * (q.shape[-1] ** -0.5)
    if is_causal:
        mask = torch.ones(q.shape[-2], k.shape[-2], dtype=torch.bool, device=q.device).tril(k.shape[-2] - q.shape[-2])
    if mask is not None:
        scores = scores.masked_fill(~mask, float("-inf"))
    weights = scores.softmax(dim=-1)
    if dropout > 0:
        weights = F.dropout(weights, dropout)
    return weights @ v


class CausalSelfAttention(nn.Module):
    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        self.n_head = config.n_head
        self.head_dim = config.n_embd // config.n_head
        self.qkv = nn.Linear(config.n_embd, 3 * config.n_embd)
        self.proj = nn.Linear(config.n_embd, config.n_embd)
        self.dropout = config.dropout
        self.resid_dropout = nn.Dropout(config.dropout)

    def forward(self, x: torch.Tensor, cache: KVCache | None = None, layer: int = 0) -> torch.Tensor:
        batch, time, width = x.shape
        q, k, v = self.qkv(x).split(width, dim=2)
        q, k, v = (t.view(batch, time, self.n_head, self.head_dim).transpose(1, 2) for t in (q, k, v))
        dropout = self.dropout if self.training else 0.0
        if cache is None or cache.length == 0:
            if cache is not None:
                cache.append(layer, k, v)
            y = _attention(q, k, v, dropout, is_causal=True)
        else:
            past = cache.length
            k, v = cache.append(layer, k, v)
            if time == 1:  # a single new token sees everything: no mask needed
                y = _attention(q, k, v, dropout)
            else:  # new token i sees all cached positions and new tokens <= i
                mask = torch.ones(time, past + time, dtype=torch.bool, device=x.device).tril(diagonal=past)
                y = _attention(q, k, v, dropout, mask=mask)
        y = y.transpose(1, 2).reshape(batch, time, width)
        return self.resid_dropout(self.proj(y))


class Block(nn.Module):
    """Pre-LayerNorm transformer block: causal self-attention then a 4x MLP, both residual."""

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        self.ln_1 = nn.LayerNorm(config.n_embd)
        self.attn = CausalSelfAttention(config)
        self.ln_2 = nn.LayerNorm(config.n_embd)
        self.mlp = nn.Sequential(
            nn.Linear(config.n_embd, 4 * config.n_embd),
            nn.GELU(),
            nn.Linear(4 * config.n_embd, config.n_embd),
            nn.Dropout(config.dropout),
        )

    def forward(self, x: torch.Tensor, cache: KVCache | None = None, layer: int = 0) -> torch.Tensor:
        x = x + self.attn(self.ln_1(x), cache, layer)
        return x + self.mlp(self.ln_2(x))


class CausalTransformer(nn.Module):
    """A stack of causal blocks followed by a final LayerNorm.

    :param config: the sizes
    """

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        self.config = config
        self.drop = nn.Dropout(config.dropout)
        self.blocks = nn.ModuleList(Block(config) for _ in range(config.n_layer))
        self.ln_f = nn.LayerNorm(config.n_embd)

    def new_cache(self, max_length: int | None = None) -> KVCache:
        """An empty cache for sequences of up to ``max_length`` (default ``block_size``) positions."""
        return KVCache(self.config.n_layer, max_length or self.config.block_size)

    def forward(self, x: torch.Tensor, cache: KVCache | None = None) -> torch.Tensor:
        """Map ``(batch, time, n_embd)`` features causally; with a cache, ``x`` holds only the new positions."""
        if x.dim() != 3 or x.shape[-1] != self.config.n_embd:
            raise ValueError(f"expected features of shape (batch, time, {self.config.n_embd}), got {tuple(x.shape)}")
        past = cache.length if cache is not None else 0
        if past + x.shape[1] > self.config.block_size:
            raise ValueError(f"sequence of {past + x.shape[1]} positions exceeds block_size={self.config.block_size}")
        x = self.drop(x)
        for layer, block in enumerate(self.blocks):
            x = block(x, cache, layer)
        if cache is not None:
            cache.advance(x.shape[1])
        return self.ln_f(x)


def init_gpt_weights(module: nn.Module) -> None:
    """GPT-2 initialisation: N(0, 0.02) linear/embedding weights, zero biases, unit LayerNorm (use with ``Module.apply``)."""
    if isinstance(module, nn.Linear):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.Embedding):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


def configure_adamw(
    model: nn.Module,
    learning_rate: float,
    weight_decay: float = 0.1,
    betas: tuple[float, float] = (0.9, 0.95),
) -> torch.optim.AdamW:
    """AdamW with weight decay on the weights of linear layers only (not biases, LayerNorms, embeddings, codebooks)."""
    decay, no_decay = [], []
    for module in model.modules():
        for name, parameter in module.named_parameters(recurse=False):
            if not parameter.requires_grad:
                continue
            (decay if isinstance(module, nn.Linear) and name == "weight" else no_decay).append(parameter)
    groups = [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=learning_rate, betas=betas)
