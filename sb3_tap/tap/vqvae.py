"""TAP's state-conditional VQ-VAE (Section 3.1 of the paper).

Encoder: step tokens [s, a, r, V, flag] -> linear embedding + positions -> causal transformer -> 1-D max pooling with
kernel = stride = L -> linear -> vector quantisation (one code per L steps).
Decoder: each code concatenated with the first state s1 and projected ("mixing"), tiled L times, positions added,
causal transformer, final LayerNorm, a linear head predicting s (as an offset from s1), a, r, V and the past-end flag.

Both transformers are causal and the codes are in temporal order, so the first n codes decode the first n*L steps
exactly, whatever follows: the planner decodes code by code with a key/value cache. For it the VQ-VAE offers
incremental decoding by code index (:meth:`TrajectoryVQVAE.decoding_context`, :meth:`~TrajectoryVQVAE.decode_step`),
the objective's columns of the head alone (:meth:`~TrajectoryVQVAE.objective_head`) and the tail of :meth:`decode`
(:meth:`~TrajectoryVQVAE.features_to_steps`), so that the search never reads the decoder's internals.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from sb3_tap.common.transformer import CausalTransformer, KVCache, TransformerConfig, init_gpt_weights
from sb3_tap.data.layout import TokenLayout


class EMAVectorQuantizer(nn.Module):
    """Nearest-neighbour quantisation against a codebook updated by exponential moving averages (van den Oord 2017).

    :param n_codes: codebook size K
    :param code_dim: code width
    :param decay: EMA decay of the cluster sizes and sums
    :param eps: Laplace smoothing of the cluster sizes
    :param restart_dead_codes: re-initialise codes whose EMA usage falls below ``dead_threshold`` to random encoder
        outputs of the current batch (off in the paper)
    :param dead_threshold: EMA cluster size under which a code counts as dead
    """

    embedding: torch.Tensor  # buffers (EMA codebook)
    cluster_size: torch.Tensor
    embedding_sum: torch.Tensor

    def __init__(
        self,
        n_codes: int,
        code_dim: int,
        decay: float = 0.99,
        eps: float = 1e-5,
        restart_dead_codes: bool = False,
        dead_threshold: float = 1e-2,
    ) -> None:
        super().__init__()
        self.n_codes, self.code_dim, self.decay, self.eps = n_codes, code_dim, decay, eps
        self.restart_dead_codes, self.dead_threshold = restart_dead_codes, dead_threshold
        # small codes near the (GPT-initialised, small) encoder outputs, so that many codes are reachable at the start
        embedding = torch.empty(n_codes, code_dim).uniform_(-1.0 / n_codes, 1.0 / n_codes)
        self.register_buffer("embedding", embedding)
        self.register_buffer("cluster_size", torch.ones(n_codes))
        self.register_buffer("embedding_sum", embedding.clone())

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """Index of the nearest code of every vector of ``x`` (..., code_dim)."""
        flat = x.reshape(-1, self.code_dim).float()
        distances = flat.pow(2).sum(1, keepdim=True) - 2 * flat @ self.embedding.t() + self.embedding.pow(2).sum(1)
        return distances.argmin(1).view(x.shape[:-1])

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        return F.embedding(indices, self.embedding)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Quantise ``x`` (..., code_dim).

        :return: straight-through quantised vectors, code indices, commitment loss ||x - sg(e)||^2, codebook stats
        """
        indices = self.nearest(x)
        quantized = self.lookup(indices)
        one_hot = F.one_hot(indices.reshape(-1), self.n_codes).float()
        if self.training:
            self._ema_update(x.reshape(-1, self.code_dim).detach().float(), one_hot)
        commitment = F.mse_loss(x.float(), quantized.detach())
        quantized = x + (quantized - x).detach()  # straight-through gradient to the encoder
        probs = one_hot.mean(0)
        stats = {
            "perplexity": torch.exp(-(probs * torch.log(probs + 1e-10)).sum()),
            "code_usage": (probs > 0).float().mean(),
        }
        return quantized, indices, commitment, stats

    @torch.no_grad()
    def _ema_update(self, flat: torch.Tensor, one_hot: torch.Tensor) -> None:
        self.cluster_size.mul_(self.decay).add_(one_hot.sum(0), alpha=1 - self.decay)
        self.embedding_sum.mul_(self.decay).add_(one_hot.t() @ flat, alpha=1 - self.decay)
        total = self.cluster_size.sum()
        smoothed = (self.cluster_size + self.eps) / (total + self.n_codes * self.eps) * total
        self.embedding.copy_(self.embedding_sum / smoothed.unsqueeze(1))
        if self.restart_dead_codes:
            dead = self.cluster_size < self.dead_threshold
            n_dead = int(dead.sum())
            if n_dead:
                replacements = flat[torch.randint(len(flat), (n_dead,), device=flat.device)]
                self.embedding[dead] = replacements
                self.embedding_sum[dead] = replacements
                self.cluster_size[dead] = 1.0


@dataclass
class DecodingContext:
    """The decoder's mixing layer split for incremental decoding of N observations' candidates.

    ``mix([e_z, s]) = W_z e_z + W_s s + b``: the per-code table and the per-observation term are computed once per plan
    (in float32, so that their sum rounds like the layer's own output) instead of one matmul over [code, state] for every
    candidate and step.

    :param code_terms: ``W_z e_z`` of every code (K, width), float32
    :param observation_terms: ``W_s s + b`` of every observation (N, width), float32
    """

    code_terms: torch.Tensor
    observation_terms: torch.Tensor


class ObjectiveHead:
    """The decoder head's reward, value and flag rows alone: what a planner scores a decoded step with.

    Computing 3 of the head's ``token_dim`` outputs during a search keeps its cost independent of the token size.

    :param head: the VQ-VAE's head (a linear layer over decoder features)
    :param layout: the token layout (which rows of the head are reward, value and flag)
    :param token_mean: per-column mean to de-normalise reward and value (token_dim,)
    :param token_std: per-column std (token_dim,)
    """

    def __init__(self, head: nn.Linear, layout: TokenLayout, token_mean: torch.Tensor, token_std: torch.Tensor) -> None:
        columns = layout.objective_columns
        self.weight, self.bias = head.weight[columns], head.bias[columns]
        self.mean, self.std = token_mean[columns[:2]], token_std[columns[:2]]

    def __call__(self, features: torch.Tensor) -> torch.Tensor:
        """De-normalised reward, value and flag probability (..., 3), float32, of decoder features (..., width)."""
        out = F.linear(features.to(self.weight.dtype), self.weight, self.bias).float()
        return torch.cat([out[..., :2] * self.std + self.mean, torch.sigmoid(out[..., 2:])], dim=-1)


@dataclass
class VQVAEOutput:
    """Reconstruction and auxiliary quantities of one VQ-VAE forward pass."""

    reconstruction: torch.Tensor  # (B, T, token_dim): s, a, r, V and the flag logit
    indices: torch.Tensor  # (B, T // L)
    commitment: torch.Tensor
    codebook_stats: dict[str, torch.Tensor]


class TrajectoryVQVAE(nn.Module):
    """State-conditional VQ-VAE over trajectory windows.

    :param observation_dim: S
    :param action_dim: A
    :param sequence_length: T, steps per training window (a multiple of ``latent_step``)
    :param latent_step: L, steps per code
    :param n_codes: K
    :param code_dim: width of a code
    :param transformer: sizes of the encoder and decoder transformers (``block_size`` is set to T)
    :param ema_decay: codebook EMA decay
    :param restart_dead_codes: see :class:`EMAVectorQuantizer`
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        sequence_length: int,
        latent_step: int,
        n_codes: int,
        code_dim: int,
        transformer: TransformerConfig,
        ema_decay: float = 0.99,
        restart_dead_codes: bool = False,
    ) -> None:
        super().__init__()
        if sequence_length % latent_step != 0:
            raise ValueError(f"sequence_length must be a multiple of latent_step={latent_step}, got {sequence_length}")
        self.observation_dim, self.action_dim = observation_dim, action_dim
        self.layout = TokenLayout(observation_dim, action_dim)
        self.token_dim = self.layout.token_dim
        self.sequence_length, self.latent_step = sequence_length, latent_step
        width = transformer.n_embd
        config = TransformerConfig(transformer.n_layer, transformer.n_head, width, sequence_length, transformer.dropout)
        self.embed = nn.Linear(self.token_dim, width)
        self.encoder_pos = nn.Parameter(torch.zeros(1, sequence_length, width))
        self.encoder = CausalTransformer(config)
        self.to_code = nn.Linear(width, code_dim)
        self.quantizer = EMAVectorQuantizer(n_codes, code_dim, decay=ema_decay, restart_dead_codes=restart_dead_codes)
        self.mix = nn.Linear(code_dim + observation_dim, width)
        self.decoder_pos = nn.Parameter(torch.zeros(1, sequence_length, width))
        self.decoder = CausalTransformer(config)
        self.head = nn.Linear(width, self.token_dim)
        self.apply(init_gpt_weights)

    def encode(self, tokens: torch.Tensor) -> torch.Tensor:
        """Continuous code vectors (B, T // L, code_dim) before quantisation."""
        features = self.encoder(self.embed(tokens) + self.encoder_pos[:, : tokens.shape[1]])
        pooled = F.max_pool1d(features.transpose(1, 2), self.latent_step, self.latent_step).transpose(1, 2)
        return self.to_code(pooled)

    def decode(self, codes: torch.Tensor, first_observation: torch.Tensor, cache: KVCache | None = None) -> torch.Tensor:
        """Decode code vectors (B, n, code_dim) given s1 (B, S) into n * L steps (B, n * L, token_dim).

        With a cache holding the first m codes' steps, ``codes`` are only the new ones and decode steps m*L onwards.
        """
        n = codes.shape[1]
        state = first_observation[:, None, :].expand(-1, n, -1)
        mixed = self.mix(torch.cat([codes, state.to(codes.dtype)], dim=-1))
        return self.features_to_steps(self._decode_mixed(mixed, cache), first_observation)

    def _decode_mixed(self, mixed: torch.Tensor, cache: KVCache | None) -> torch.Tensor:
        """Decoder features (B, n * L, width) of mixed codes (B, n, width): each tiled L times, positions added.

        The positions continue after those the cache holds (if any).
        """
        rows, n, width = mixed.shape
        start = cache.length if cache is not None else 0
        positions = self.decoder_pos[0, start : start + n * self.latent_step].view(n, self.latent_step, width)
        tiled = (mixed[:, :, None, :] + positions).view(rows, n * self.latent_step, width)
        return self.decoder(tiled, cache)

    def features_to_steps(self, features: torch.Tensor, first_observation: torch.Tensor) -> torch.Tensor:
        """Decoded steps (B, T, token_dim) of decoder features (B, T, width): the head, with states as offsets from s1.

        :param features: final decoder features
        :param first_observation: s1 (B, S)
        :return: normalised s, a, r, V and the flag logit (the output of :meth:`decode`)
        """
        out = self.head(features)
        observation = out[..., self.layout.observation] + first_observation[:, None, :]
        return torch.cat([observation, out[..., self.layout.observation.stop :]], dim=-1)

    def decoding_context(self, first_observation: torch.Tensor) -> DecodingContext:
        """What :meth:`decode_step` needs of N observations s1 (N, S): the mixing layer's code and state terms."""
        weight, code_dim = self.mix.weight.float(), self.quantizer.code_dim
        code_terms = self.quantizer.embedding.float() @ weight[:, :code_dim].t()
        return DecodingContext(code_terms, F.linear(first_observation.float(), weight[:, code_dim:], self.mix.bias.float()))

    def decode_step(
        self, codes: torch.Tensor, context: DecodingContext, observation_index: torch.Tensor, cache: KVCache | None = None
    ) -> torch.Tensor:
        """Decoder features (rows, m * L, width) of code indices (rows, m), the steps after those the cache holds.

        The incremental form of :meth:`decode` up to its head (:meth:`features_to_steps` finishes it): row j decodes
        from observation ``observation_index[j]`` of ``context``. With a cache holding the first codes' steps (each row's
        own), ``codes`` are only the new ones; without one they are the whole sequence.

        :param codes: code indices (rows, m)
        :param context: :meth:`decoding_context` of the observations
        :param observation_index: the observation of every row (rows,)
        :param cache: the decoder's key/value cache (:meth:`new_decoder_cache`), extended in place
        """
        mixed = context.code_terms[codes] + context.observation_terms[observation_index, None, :]
        return self._decode_mixed(mixed.to(self.decoder_dtype), cache)

    def objective_head(self, token_mean: torch.Tensor, token_std: torch.Tensor) -> ObjectiveHead:
        """The head's reward / value / flag rows, de-normalised with the token statistics (see :class:`ObjectiveHead`)."""
        return ObjectiveHead(self.head, self.layout, token_mean, token_std)

    @property
    def decoder_dtype(self) -> torch.dtype:
        """The dtype the decoder computes in (its weights'; bfloat16 for the planner's bfloat16 copy)."""
        return self.decoder_pos.dtype

    def new_decoder_cache(self) -> KVCache:
        return self.decoder.new_cache(self.sequence_length)

    def forward(self, tokens: torch.Tensor) -> VQVAEOutput:
        quantized, indices, commitment, stats = self.quantizer(self.encode(tokens))
        reconstruction = self.decode(quantized, tokens[:, 0, : self.observation_dim])
        return VQVAEOutput(reconstruction, indices, commitment, stats)
