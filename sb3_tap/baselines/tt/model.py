"""The Trajectory Transformer model (Janner et al., 2021): a GPT over per-dimension discretised transitions.

Every transition ``(s, a, r, V)`` becomes ``D = S + A + 2`` tokens, one per dimension, each an index into ``n_bins``
bins of that dimension (:class:`Discretizer`). A sequence of ``K`` transitions is ``K * D`` tokens laid out
transition after transition::

    s^0 .. s^(S-1)  a^0 .. a^(A-1)  r  V   s^0 ...

Windows always start at a transition boundary (training windows and the planner's cropped context alike), so the
dimension of the token at position ``p`` of a window is ``p % D``. The model embeds a token with a table of
``D * n_bins`` entries (the token index plus ``dimension * n_bins``, so each dimension has its own embeddings) plus a
learned position embedding, runs the shared :class:`~sb3_tap.common.transformer.CausalTransformer`, and reads the
logits of the *next* token with the output head of the dimension that token belongs to (one ``(width, n_bins)``
matrix per dimension, applied in one batched product).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sb3_tap.common.transformer import CausalTransformer, KVCache, TransformerConfig, init_gpt_weights
from sb3_tap.data.layout import TokenLayout

DISCRETIZERS = ("quantile", "uniform")


class Discretizer(nn.Module):
    """Per-dimension binning of continuous values into ``n_bins`` tokens; the bins live in buffers (saved with a model).

    ``quantile`` bins (Trajectory Transformer's default) hold about the same number of data points each; ``uniform``
    bins split ``[min, max]`` of the data evenly. A value is encoded as the bin it falls in (values outside the data
    range go to the first / last bin) and decoded as the bin centre, the midpoint of its edges.

    :param n_dims: number of dimensions (``D`` for a transition)
    :param n_bins: bins per dimension
    """

    edges: torch.Tensor
    centres: torch.Tensor

    def __init__(self, n_dims: int, n_bins: int = 100) -> None:
        super().__init__()
        if n_dims < 1 or n_bins < 2:
            raise ValueError(f"a discretizer needs n_dims >= 1 and n_bins >= 2, got n_dims={n_dims}, n_bins={n_bins}")
        self.n_dims = n_dims
        self.n_bins = n_bins
        # Until fitted: uniform bins on [-1, 1], so that a policy with random weights (latency runs) can plan.
        self.register_buffer("edges", torch.linspace(-1.0, 1.0, n_bins + 1).repeat(n_dims, 1))
        self.register_buffer("centres", torch.zeros(n_dims, n_bins))
        self._update_centres()

    def _update_centres(self) -> None:
        self.centres.copy_(0.5 * (self.edges[:, :-1] + self.edges[:, 1:]))

    def fit(self, data: np.ndarray, method: str = "quantile") -> None:
        """Set the bins from ``data``.

        :param data: ``(n_points, n_dims)`` values
        :param method: ``"quantile"`` or ``"uniform"``
        """
        data = np.asarray(data, dtype=np.float64)
        if data.ndim != 2 or data.shape[1] != self.n_dims or len(data) == 0:
            raise ValueError(f"expected data of shape (n_points > 0, {self.n_dims}), got {data.shape}")
        if method == "quantile":
            edges = np.quantile(data, np.linspace(0.0, 1.0, self.n_bins + 1), axis=0).T
        elif method == "uniform":
            low, high = data.min(axis=0), data.max(axis=0)
            edges = low[:, None] + (high - low)[:, None] * np.linspace(0.0, 1.0, self.n_bins + 1)[None]
        else:
            raise ValueError(f"discretizer method must be one of {DISCRETIZERS}, got {method!r}")
        # Round-off of np.quantile can break monotonicity by an ulp; searchsorted needs sorted edges.
        edges = np.maximum.accumulate(edges, axis=1)
        self.edges.copy_(torch.as_tensor(edges, dtype=self.edges.dtype))
        self._update_centres()

    def encode(self, values: torch.Tensor, dims: slice = slice(None)) -> torch.Tensor:
        """Bin indices of ``values``.

        :param values: ``(..., n)`` values of the dimensions ``dims``
        :param dims: which dimensions the last axis holds
        :return: ``(..., n)`` int64 tokens in ``[0, n_bins)``
        """
        inner = self.edges[dims, 1:-1].to(values.dtype)  # (n, n_bins - 1) interior edges
        flat = values.reshape(-1, inner.shape[0]).T.contiguous()  # searchsorted wants one sorted row per dimension
        tokens = torch.searchsorted(inner.contiguous(), flat, right=True)
        return tokens.T.reshape(values.shape)

    def decode(self, tokens: torch.Tensor, dims: slice = slice(None)) -> torch.Tensor:
        """Bin centres of ``tokens``.

        :param tokens: ``(..., n)`` tokens of the dimensions ``dims``
        :param dims: which dimensions the last axis holds
        :return: ``(..., n)`` values
        """
        centres = self.centres[dims]  # (n, n_bins)
        flat = tokens.reshape(-1, centres.shape[0]).T
        return torch.gather(centres, 1, flat).T.reshape(tokens.shape)

    def expectation(self, probs: torch.Tensor, dim: int) -> torch.Tensor:
        """Mean of dimension ``dim`` under a distribution over its bins (TT's ``percentile="mean"`` value estimate).

        :param probs: ``(..., n_bins)`` probabilities
        :param dim: the dimension
        :return: ``(...)`` expected values
        """
        return probs @ self.centres[dim].to(probs.dtype)


class TrajectoryGPT(nn.Module):
    """GPT over discretised transitions (see the module docstring for the layout).

    :param obs_dim: observation size S
    :param act_dim: action size A
    :param n_bins: bins (vocabulary) per dimension
    :param block_size: the longest window in tokens (training uses ``sequence_length * D - 1`` input tokens)
    :param n_layer: transformer blocks
    :param n_head: attention heads
    :param n_embd: feature width
    :param dropout: dropout probability (embeddings, attention, residuals)
    """

    dimension_offsets: torch.Tensor  # buffer

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        n_bins: int,
        block_size: int,
        n_layer: int = 4,
        n_head: int = 4,
        n_embd: int = 128,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.layout = TokenLayout(obs_dim, act_dim, has_flag=False)  # [s, a, r, V]
        self.transition_dim = self.layout.token_dim
        self.n_bins = n_bins
        self.block_size = block_size
        config = TransformerConfig(n_layer=n_layer, n_head=n_head, n_embd=n_embd, block_size=block_size, dropout=dropout)
        self.transformer = CausalTransformer(config)
        self.token_embedding = nn.Embedding(self.transition_dim * n_bins, n_embd)
        self.position_embedding = nn.Parameter(torch.zeros(block_size, n_embd))
        # head_weight[d] maps features to the logits of a token of dimension d (TT's heads have no bias).
        self.head_weight = nn.Parameter(torch.empty(self.transition_dim, n_embd, n_bins))
        self.apply(init_gpt_weights)
        nn.init.normal_(self.head_weight, mean=0.0, std=0.02)
        self.register_buffer("dimension_offsets", torch.arange(self.transition_dim) * n_bins, persistent=False)

    def new_cache(self, max_length: int) -> KVCache:
        """An empty key/value cache for sequences of up to ``max_length`` tokens."""
        return self.transformer.new_cache(max_length)

    def features(self, tokens: torch.Tensor, cache: KVCache | None = None) -> torch.Tensor:
        """Transformer features of ``tokens``.

        :param tokens: ``(batch, time)`` int64 tokens of a window starting at a transition boundary; with a cache, only
            the tokens after the cached ones
        :param cache: key/value cache of the earlier tokens of the window, or None
        :return: ``(batch, time, n_embd)`` features; position ``p`` gives the logits of token ``p + 1``
        """
        start = cache.length if cache is not None else 0
        positions = torch.arange(start, start + tokens.shape[1], device=tokens.device)
        if positions[-1] >= self.block_size:
            raise ValueError(f"window of {start + tokens.shape[1]} tokens exceeds block_size={self.block_size}")
        ids = tokens + self.dimension_offsets[positions % self.transition_dim]
        x = self.token_embedding(ids) + self.position_embedding[positions]
        return self.transformer(x, cache)

    def logits(self, features: torch.Tensor, start: int = 0) -> torch.Tensor:
        """Next-token logits of every position.

        :param features: ``(batch, time, n_embd)`` features of positions ``start .. start + time - 1`` of a window
        :param start: window position of the first feature
        :return: ``(batch, time, n_bins)`` logits of the tokens at positions ``start + 1 ..``
        """
        target_dims = torch.arange(start + 1, start + 1 + features.shape[1], device=features.device) % self.transition_dim
        return torch.einsum("btw,twv->btv", features, self.head_weight[target_dims])

    def next_logits(self, features: torch.Tensor, dim: int) -> torch.Tensor:
        """Logits of one next token of dimension ``dim``.

        :param features: ``(batch, n_embd)`` features of the position before it
        :param dim: dimension (in ``[0, D)``) of the token being predicted
        :return: ``(batch, n_bins)`` logits
        """
        return features @ self.head_weight[dim]

    def loss(self, tokens: torch.Tensor, mask: torch.Tensor, dim_weights: torch.Tensor) -> torch.Tensor:
        """Weighted cross-entropy of next-token prediction over windows of whole transitions.

        :param tokens: ``(batch, K, D)`` int tokens of ``K`` transitions
        :param mask: ``(batch, K)`` 1 on real transitions, 0 on padding past an episode end (not predicted)
        :param dim_weights: ``(D,)`` loss weight of each dimension (TT weights action tokens more)
        :return: the mean weighted loss over the predicted real tokens
        """
        batch = tokens.shape[0]
        flat = tokens.reshape(batch, -1).long()
        inputs, targets = flat[:, :-1], flat[:, 1:]
        logits = self.logits(self.features(inputs))
        losses = F.cross_entropy(logits.reshape(-1, self.n_bins), targets.reshape(-1), reduction="none").view_as(targets)
        real = mask[:, :, None].to(losses.dtype).expand(-1, -1, self.transition_dim).reshape(batch, -1)[:, 1:]
        weights = real * dim_weights.to(losses.dtype).repeat(tokens.shape[1])[1:]
        # Normalised by the number of real targets, so padding-heavy batches do not shrink the gradient.
        return (losses * weights).sum() / real.sum().clamp(min=1.0)
