"""A small GPT-style causal transformer with a key/value cache.

One block serves every sequence model of the package: TAP's encoder, decoder and prior, and the Trajectory-Transformer
baseline. Embeddings and output heads belong to the callers (their token layouts differ); this module only maps
``(batch, time, width)`` features to features of the same shape, causally.

The cache makes incremental decoding exact: because attention is causal, appending tokens never changes the outputs of
earlier positions, so a planner can feed only the new tokens and attend to the cached keys/values of the old ones.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TypeVar

import torch
import torch.nn.functional as F
from torch import nn

from sb3_tap.common.precision import native_bfloat16

ModuleT = TypeVar("ModuleT", bound=nn.Module)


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
    a beam search reorders the cache after every step, and a contiguous gather along the batch axis is 1.2-3x cheaper
    than gathering from a strided, preallocated buffer (measured, benchmarks/NOTES.md). In CPU inference they
    are stored in (at least) float32, which is what the attention computes in (see :func:`_cpu_inference_attention`).

    A beam search re-lays the cache with :meth:`reorder` (one entry per sequence it keeps or extends).

    :param n_layer: number of layers to cache
    :param max_length: capacity in positions
    """

    def __init__(self, n_layer: int, max_length: int) -> None:
        self.keys: list[torch.Tensor | None] = [None] * n_layer
        self.values: list[torch.Tensor | None] = [None] * n_layer
        self.length = 0
        self.max_length = max_length

    @property
    def batch_size(self) -> int:
        return 0 if self.keys[0] is None else self.keys[0].shape[0]

    def _check_capacity(self, n_new: int) -> None:
        if self.length + n_new > self.max_length:
            raise ValueError(f"KV cache overflow: {self.length + n_new} positions requested, capacity is {self.max_length}")

    @staticmethod
    def _storage_dtype(x: torch.Tensor) -> torch.dtype:
        if x.device.type == "cpu" and not torch.is_grad_enabled():
            return torch.promote_types(x.dtype, torch.float32)
        return x.dtype

    def append(self, layer: int, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Store the new keys/values of ``layer`` after the cached ones; return all keys/values so far."""
        self._check_capacity(k.shape[2])
        past_k, past_v = self.keys[layer], self.values[layer]
        if past_k is not None and past_v is not None:
            k, v = torch.cat([past_k, k], dim=2), torch.cat([past_v, v], dim=2)  # cat promotes to the cache's dtype
        else:
            dtype = self._storage_dtype(k)
            k = k.to(dtype, memory_format=torch.contiguous_format)
            v = v.to(dtype, memory_format=torch.contiguous_format)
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


# Above this many keys the fused CPU kernel is as fast as the plain matmuls for float32 inference (long
# Trajectory-Transformer windows); below it, its per-call cost dominates (measured in benchmarks/NOTES.md).
FUSED_MIN_KEYS = 64
# CPU training in float32 takes the fused kernel (forward + backward 1.7-2.4x faster than plain matmuls at batch 128,
# width 128, 24 steps); in bfloat16 its backward is 3-6x slower than plain matmuls (benchmarks/NOTES.md).
FUSED_CPU_TRAINING = True
# torch's CPU softmax over a last dimension shorter than this takes a slow path (7x slower at 15 than at 24 keys).
_SOFTMAX_MIN_KEYS = 16


@functools.lru_cache(maxsize=512)
def _attention_masks(queries: int, keys: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Causal masks for ``queries`` new positions after ``keys - queries`` cached ones: (allowed, additive float32)."""
    past = keys - queries
    position = torch.arange(queries, device=device)
    own = position[None, :] <= position[:, None]
    allowed = torch.cat([torch.ones(queries, past, dtype=torch.bool, device=device), own], dim=1)
    return allowed, torch.zeros(queries, keys, device=device).masked_fill_(~allowed, float("-inf"))


def _contiguous_as(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """``x`` as a contiguous tensor of at least ``dtype``'s precision, with at most one copy (conversion and layout)."""
    dtype = torch.promote_types(x.dtype, dtype) if dtype == torch.float32 else dtype
    if x.dtype == dtype:
        return x.contiguous()
    return x.to(dtype, memory_format=torch.contiguous_format)


def _cpu_inference_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """Attention for CPU inference, in float32 whatever the inputs' dtype; returns float32 (..., queries, head_dim).

    Three batched float32 matmuls with the scale and the mask folded into the first (``baddbmm``), and the softmax in
    float32: in bfloat16 the small batched matmuls are no faster, and a broadcasting subtract or a softmax over a few
    dozen keys is 5-10x slower than in float32 (measured in benchmarks/NOTES.md); float32 scores are also more
    accurate (SDPA's bfloat16 kernels accumulate in float32 too).
    """
    *batch, queries, head_dim = q.shape
    keys = k.shape[-2]
    q, k, v = (_contiguous_as(t, torch.float32).view(-1, t.shape[-2], head_dim) for t in (q, k, v))
    scale = head_dim**-0.5
    if bias is None:
        scores = torch.bmm(q, k.transpose(1, 2)).mul_(scale)
    else:
        scores = torch.baddbmm(bias.to(q.dtype), q, k.transpose(1, 2), alpha=scale)
    if keys >= _SOFTMAX_MIN_KEYS:
        weights = scores.softmax(dim=-1)
    else:  # the max/exp/sum the softmax stands for, in place (nothing else holds the scores)
        scores.sub_(scores.amax(dim=-1, keepdim=True)).exp_()
        weights = scores.div_(scores.sum(dim=-1, keepdim=True))
    return torch.bmm(weights, v).view(*batch, queries, head_dim)


def _attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, dropout: float, causal: bool = True) -> torch.Tensor:
    """Scaled dot-product attention of ``q`` (..., queries, head_dim), the last of the ``keys`` positions of ``k``/``v``.

    ``causal``: query i sees the positions up to its own (see :func:`_attention_masks`); otherwise every
    query sees every key. Returns float32 for CPU inference (the caller casts while merging heads), else ``q``'s dtype.

    On CUDA, for float32 training on CPU, and for float32 inference over long key sequences on CPU, this is the fused
    ``scaled_dot_product_attention``. Elsewhere on CPU (bfloat16, and the planner's short sequences with a large batch
    of (sequence, head) pairs) plain batched matmuls are faster than the fused kernel (its bfloat16 backward is 3-6x
    slower, and its per-call cost dominates short inference calls) and than SDPA's own math backend (extra casts and
    copies). Inference goes through :func:`_cpu_inference_attention`. Measured in benchmarks/NOTES.md.
    """
    queries, keys = q.shape[-2], k.shape[-2]
    masks = _attention_masks(queries, keys, q.device) if causal and queries > 1 else None
    inference = not torch.is_grad_enabled() and dropout == 0.0
    fused_on_cpu = q.dtype == torch.float32 and (keys >= FUSED_MIN_KEYS if inference else FUSED_CPU_TRAINING)
    if q.device.type != "cpu" or fused_on_cpu:
        k, v = k.to(q.dtype), v.to(q.dtype)
        if masks is not None and queries == keys:
            return F.scaled_dot_product_attention(q, k, v, dropout_p=dropout, is_causal=True)
        mask = None if masks is None else masks[0]
        return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout)
    if inference:
        return _cpu_inference_attention(q, k, v, None if masks is None else masks[1])
    scores = (q @ k.transpose(-2, -1)) * (q.shape[-1] ** -0.5)
    if masks is not None:
        scores = scores.masked_fill(~masks[0], float("-inf"))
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
        dropout = self.dropout if self.training else 0.0
        qkv = self.qkv(x).view(batch, time, 3, self.n_head, self.head_dim)
        q, k, v = (qkv[:, :, i].transpose(1, 2) for i in range(3))  # (batch, heads, time, head_dim)
        if cache is not None:
            k, v = cache.append(layer, k, v)
        y = _attention(q, k, v, dropout)
        # merge the heads (and cast back from float32 attention) in one copy
        y = _contiguous_as(y.transpose(1, 2), x.dtype).view(batch, time, width)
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


def _packed_linears_available() -> bool:
    return (
        torch.backends.mkldnn.is_available()
        and native_bfloat16("cpu")  # oneDNN refuses to pack bfloat16 weights without it
        and hasattr(torch.ops.mkldnn, "_linear_pointwise")
        and hasattr(torch.ops.mkldnn, "_reorder_linear_weight")
    )


class PackedLinear(nn.Module):
    """A bfloat16 :class:`~torch.nn.Linear` for CPU inference, its weight reordered once into oneDNN's blocked layout.

    ``F.linear`` in bfloat16 reorders the weight on every call: for the planner's small matmuls (64-768 rows of width
    128) that is about 20% of the call (measured in benchmarks/NOTES.md). Results are the same. ``activation="gelu"``
    fuses the (exact) GELU that follows the layer into the matmul. Anything but bfloat16 CPU inference falls back to
    ``F.linear`` on the dense weight, which stays as ``weight``.

    :param linear: the layer (its parameters are shared, not copied)
    :param activation: "none" or "gelu"
    """

    def __init__(self, linear: nn.Linear, activation: str = "none") -> None:
        super().__init__()
        self.in_features, self.out_features = linear.in_features, linear.out_features
        self.weight, self.bias = linear.weight, linear.bias
        self.activation = activation
        self._packed = torch.ops.mkldnn._reorder_linear_weight(linear.weight.detach())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() or x.device.type != "cpu" or x.dtype != self._packed.dtype:
            y = F.linear(x, self.weight, self.bias)
            return F.gelu(y) if self.activation == "gelu" else y
        algorithm = "none" if self.activation == "gelu" else ""
        return torch.ops.mkldnn._linear_pointwise(x, self._packed, self.bias, self.activation, [], algorithm)


def pack_linears_for_cpu_inference(module: ModuleT) -> ModuleT:
    """Swap every bfloat16 linear of ``module`` (in place) for a :class:`PackedLinear`, fusing ``Linear, GELU`` pairs.

    For inference-only copies (the planner's bfloat16 modules): a no-op where oneDNN's packed linear is unavailable,
    for other dtypes, and off the CPU.
    """
    if not _packed_linears_available():
        return module
    for parent in list(module.modules()):
        children = list(parent.named_children())
        for index, (name, child) in enumerate(children):
            if not isinstance(child, nn.Linear) or child.weight.dtype != torch.bfloat16 or child.weight.device.type != "cpu":
                continue
            following = children[index + 1][1] if index + 1 < len(children) else None
            fuse = isinstance(parent, nn.Sequential) and isinstance(following, nn.GELU) and following.approximate == "none"
            setattr(parent, name, PackedLinear(child, "gelu" if fuse else "none"))
            if fuse:
                setattr(parent, children[index + 1][0], nn.Identity())
    return module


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
    decay: list[nn.Parameter] = []
    no_decay: list[nn.Parameter] = []
    for module in model.modules():
        for name, parameter in module.named_parameters(recurse=False):
            if not parameter.requires_grad:
                continue
            (decay if isinstance(module, nn.Linear) and name == "weight" else no_decay).append(parameter)
    groups = [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=learning_rate, betas=betas)
