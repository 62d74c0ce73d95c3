"""Planning in TAP's latent space: beam search (Algorithm 1 of the paper) and direct sampling.

Every candidate is a sequence of codes z_1..z_n; the decoder turns it (with the current state) into n * L steps and
the objective (Eq. 4) scores it:

    g = sum_i gamma^i r_i + gamma^(nL) V_(nL-1) + alpha * min(ln p(z_1..z_n | s), threshold_n)

with r and V de-normalised and the threshold chosen by ``ood_threshold`` (:data:`OOD_THRESHOLDS`). V_t excludes r_t
(the data layer's convention), so the bootstrap of a trajectory of m decoded steps is gamma^m V_(m-1) and every planned
reward is counted exactly once. Steps the decoder flags as past the episode end (flag probability >= 0.5, and every
step after one) contribute no reward and no bootstrap. With ``bootstrap="critic"`` the last decoded step's reward and
decoded value give way to a learned V(s_(m-1)) of its decoded state (:data:`BOOTSTRAPS`). The ``"critic"`` planner
(:data:`PLANNERS`) searches the first code only: ``n_samples`` prior draws, each scored by the critic's Q(s, a_1) of
its decoded first action plus the ``ood_threshold`` rule's penalty for one code. With ``first_action_advantage = w >
0`` every candidate's objective gains ``w * (Q(s, a_1) - V(s))``, the critic's advantage of its decoded first action.

The prior and the decoder are causal, so extending a candidate never changes what was decoded before: with
``use_cache`` both keep key/value caches across beam steps (reordered when beams are re-selected) and only the new code
is fed; the uncached path re-runs the full prefix and gives the same plans.

Codes are drawn by inverting the prior's CDF (Gumbel top-k when sampling without replacement), with one torch generator
per planned observation, so planning a batch of observations draws exactly what planning each of them alone would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from sb3_tap.common.settings import check_setting_types, is_number
from sb3_tap.common.transformer import KVCache
from sb3_tap.tap.prior import LatentPrior
from sb3_tap.tap.vqvae import DecodingContext, TrajectoryVQVAE

if TYPE_CHECKING:
    from sb3_tap.common.expectile import ExpectileCritic

#: How candidates are searched:
#:
#: - ``"beam"``: the paper's beam search over the H / L codes (Algorithm 1).
#: - ``"prior"`` / ``"uniform"``: ``n_samples`` whole sequences drawn from the prior / uniformly, scored by Eq. 4.
#: - ``"critic"``: ``n_samples`` first codes drawn from the prior, each scored by the model's expectile critic at the
#:   current state and the code's decoded first action, ``Q(s, a_1) + alpha * min(ln p(z_1 | s), threshold_1)``; the
#:   plan is that code's L decoded steps. Not in the paper: it selects among the prior's in-distribution codes by a
#:   learned Q at every decision, as IDQL and SfBC select among behaviour-model samples. With ``replan_every=1`` the
#:   ranking is repeated at every step, so the policy it acts by is the greedy one that an expectile Q is the value of;
#:   a bootstrap at a decoded state (``bootstrap="critic"``) has no such match: its value is that of a policy the rest
#:   of the beam's plan does not follow. Q is read at decoded actions, outside the data's own: it can only rank well
#:   what the decoder decodes well (``benchmarks/tap_first_action_support.py``).
PLANNERS = ("beam", "prior", "uniform", "critic")

#: Where the OOD penalty ``alpha * min(ln p(z_1..z_n | s), threshold_n)`` starts to act, after n of the H / L codes:
#:
#: - ``"cumulative"``: ``n * ln(beta)``, the paper's ``p < beta^n`` read at every beam step (this package's rule before
#:   the option existed). A prior whose typical code has p < beta pushes the early steps towards its most likely codes.
#: - ``"horizon"``: ``(H / L) * ln(beta)`` at every step, the reference implementation's rule (-15 for H = 15, L = 3,
#:   beta = 0.05): nearly inactive in the first steps, so early ranking is by predicted return alone.
#: - ``"entropy"``: ``sum_i -H_i + n * ln(beta)``, with H_i the entropy of the prior distribution the candidate's i-th
#:   code was drawn from: the penalty acts on codes more than a factor beta less likely than a typical draw of the
#:   prior, whatever the prior's own spread (a peaked prior gets a strict threshold, a flat one a loose one).
#: - ``"none"``: no threshold, ``alpha * ln p`` on every candidate. The best candidate is then the best of the
#:   candidates under ``p(z | s) * exp(g / alpha)``, a prior tilted by the predicted return g (its mode, when every code
#:   is a candidate); with the ``"critic"`` planner's g = Q(s, a_1) that is the policy IQL's advantage-weighted
#:   regression extracts, ``mu(a | s) exp(beta A(s, a))`` with beta = 1 / alpha (alpha in the rewards' units per nat).
OOD_THRESHOLDS = ("cumulative", "horizon", "entropy", "none")

#: What a candidate of m decoded steps is worth after its planned rewards:
#:
#: - ``"decoded"``: ``gamma^m V_(m-1)``, the value column the decoder reconstructs (the paper's): the behaviour's own
#:   discounted return-to-go, as the code encodes it.
#: - ``"critic"``: ``gamma^(m-1) V_critic(s_(m-1))`` in place of the last step's reward and that value (both estimate the
#:   return from s_(m-1)), with V_critic the model's expectile value critic (``TAP(value_critic=True)``) at the decoded
#:   state: an upper expectile of the returns the data shows from there, so a future the behaviour often falls from but
#:   need not is worth what its better continuations earn.
BOOTSTRAPS = ("decoded", "critic")


@dataclass
class PlannerConfig:
    """Settings of the latent planner (defaults: the paper's locomotion settings).

    :param horizon: planned steps H (a multiple of the latent step L)
    :param beam_width: beams kept per step B
    :param expansion: codes sampled per beam and step E (the first step samples B * E codes)
    :param discount: gamma of the objective
    :param ood_weight: alpha, weight of the out-of-distribution penalty
    :param prob_threshold: beta; the penalty is active when p(z_1..z_n | s) < beta^n
    :param planner: "beam" (beam search), "prior" (direct sampling of ``n_samples`` sequences from the prior),
        "uniform" (direct sampling of uniformly drawn codes; the penalty still uses the prior) or "critic" (``n_samples``
        first codes from the prior ranked by the value critic's Q(s, a_1); plans of L steps): see :data:`PLANNERS`
    :param n_samples: sequences (first codes for "critic") drawn by the sampling planners
    :param without_replacement: sample distinct codes (Gumbel top-k) at the first step and within each expansion
    :param use_cache: incremental decoding with key/value caches (False re-runs full prefixes; same plans)
    :param ood_threshold: where the OOD penalty starts, one of :data:`OOD_THRESHOLDS`
    :param float32_objective: under bfloat16 planning (``mixed_precision``), run the prior in float32 and compute the
        decoder's reward / value / flag columns in float32: the penalty multiplies log-probabilities by alpha (500), so
        bf16's ~0.02 nats of error per code (measured on the test model, most of it from the transformer, not the head)
        would be ~10 objective units, the size of return differences between candidates. The decoder, most of the
        cost, stays in bfloat16. False: everything in bfloat16 (the behaviour before the option)
    :param stream_per_decision: deterministic planning draws from a stream derived from (``planning_seed``, env,
        decision number within the episode), so it is reproducible without repeating the same quantiles of the prior at
        every step; False reuses ``planning_seed`` for every decision and env (the behaviour before the option)
    :param deduplicate: compute candidates that repeat a (parent sequence, code) pair once and gather the results
        (the same search; see :meth:`LatentPlanner.plan`); False computes every copy
    :param first_action_average: the plan's first action is the mean of the first actions of this many best distinct
        first codes, each ranked by the best objective of a last-step candidate that starts with it (at most the
        distinct first codes there are). The decoder is causal, so a first action depends on s and the first code
        alone, E[a_1 | s, z_1]; a code also encodes the behaviour policy's own action noise (the datasets' actions are
        sampled from a stochastic policy), which the best plan's first code carries into the env, and the mean over
        several good first codes averages some of it out. Distinct codes, not the best candidates: those mostly share
        the best plan's first code. 1: the best plan's own first action (the paper's; the default). The rest of the
        plan is the best plan's either way
    :param bootstrap: the value after a candidate's decoded steps, one of :data:`BOOTSTRAPS`: "decoded" (the paper's)
        or "critic" (the model's expectile value critic at the last decoded state)
    :param first_action_advantage: w >= 0; every candidate's objective gains ``w * (Q(s, a_1) - V(s))``, the value
        critic's advantage of its decoded first action (the step that is executed) at the current state. Not in the
        paper (0, the default, is its objective). The decoded return ranks whole futures as the behaviour would live
        them, falls included; the advantage ranks the executed action as IQL's extracted policy does (its actor
        weighs dataset actions by ``exp(beta A)``), from the data's transitions rather than the decoder's. A weight of
        a few tens moves the choice between first codes whose advantages differ by 1-2 reward units (the spread
        among a trained hopper prior's likely codes) while a decoded fall, worth hundreds, still decides
    """

    horizon: int = 15
    beam_width: int = 64
    expansion: int = 4
    discount: float = 0.99
    ood_weight: float = 500.0
    prob_threshold: float = 0.05
    planner: str = "beam"
    n_samples: int = 2048
    without_replacement: bool = False
    use_cache: bool = True
    ood_threshold: str = "cumulative"
    float32_objective: bool = False
    stream_per_decision: bool = False
    deduplicate: bool = True
    first_action_average: int = 1
    bootstrap: str = "decoded"
    first_action_advantage: float = 0.0

    def critic_settings(self) -> list[str]:
        """The settings that plan with the model's value critic, as ``name=value`` (empty: it is not used)."""
        uses = [f"{name}='critic'" for name in ("bootstrap", "planner") if getattr(self, name) == "critic"]
        # a weight that is not a positive number is refused by validate, with its own message
        if is_number(self.first_action_advantage) and self.first_action_advantage > 0:
            uses.append(f"first_action_advantage={self.first_action_advantage!r}")
        return uses

    def plan_length(self, latent_step: int) -> int:
        """The decoded steps of a plan: the horizon, or the first code's L steps for the ``"critic"`` planner."""
        return latent_step if self.planner == "critic" else self.horizon

    def _validate_critic_settings(self) -> None:
        """The checks of the settings that plan with the value critic (their types are checked already)."""
        if not 0.0 <= self.first_action_advantage < math.inf:
            raise ValueError(
                f"first_action_advantage must be a finite number >= 0 (a weight), got {self.first_action_advantage}"
            )
        if self.planner == "critic" and self.first_action_advantage != 0:
            raise ValueError(
                "planner='critic' ranks first codes by Q(s, a_1) already: expected first_action_advantage=0 with it, "
                f"got {self.first_action_advantage}"
            )
        if self.planner == "critic" and self.bootstrap == "critic":
            raise ValueError(
                "planner='critic' scores first codes by Q(s, a_1) and has no bootstrap: expected bootstrap='decoded' "
                "with it, got bootstrap='critic'"
            )

    def validate(self, latent_step: int, n_codes: int, sequence_length: int) -> None:
        """Raise a ValueError naming expected and given for settings the model cannot plan with."""
        check_setting_types(
            self,
            integers=("horizon", "beam_width", "expansion", "n_samples", "first_action_average"),
            numbers=("discount", "ood_weight", "prob_threshold", "first_action_advantage"),
            flags=("without_replacement", "use_cache", "float32_objective", "stream_per_decision", "deduplicate"),
        )
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")
        if not self.ood_weight >= 0.0:
            raise ValueError(f"ood_weight (alpha) must be >= 0 (it weighs a penalty), got {self.ood_weight}")
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}, got {self.planner!r}")
        if self.ood_threshold not in OOD_THRESHOLDS:
            raise ValueError(f"ood_threshold must be one of {OOD_THRESHOLDS}, got {self.ood_threshold!r}")
        if self.bootstrap not in BOOTSTRAPS:
            raise ValueError(f"bootstrap must be one of {BOOTSTRAPS}, got {self.bootstrap!r}")
        if self.horizon < latent_step or self.horizon % latent_step != 0:
            raise ValueError(f"horizon must be a positive multiple of latent_step={latent_step}, got {self.horizon}")
        if self.horizon > sequence_length:
            raise ValueError(f"horizon must be <= the training sequence_length={sequence_length}, got {self.horizon}")
        self._validate_critic_settings()
        if self.ood_threshold == "none" and math.isinf(self.ood_weight):
            raise ValueError(
                "ood_threshold='none' weighs every log-probability, and ln p = 0 times an infinite weight is undefined: "
                f"expected a finite ood_weight with it, got {self.ood_weight}"
            )
        if min(self.beam_width, self.expansion, self.n_samples, self.first_action_average) < 1:
            raise ValueError(
                "beam_width, expansion, n_samples and first_action_average must be positive, "
                f"got {self.beam_width}, {self.expansion}, {self.n_samples}, {self.first_action_average}"
            )
        if not 0 < self.prob_threshold <= 1:
            raise ValueError(f"prob_threshold (beta) must be in (0, 1], got {self.prob_threshold}")
        if self.without_replacement and self.planner == "beam" and self.beam_width * self.expansion > n_codes:
            raise ValueError(
                f"sampling without replacement needs beam_width * expansion <= n_codes={n_codes}, "
                f"got {self.beam_width} * {self.expansion} = {self.beam_width * self.expansion}"
            )
        if self.without_replacement and self.planner != "beam" and self.n_samples > n_codes:
            raise ValueError(f"sampling without replacement needs n_samples <= n_codes={n_codes}, got {self.n_samples}")


@dataclass
class Plan:
    """The best plan for each of N observations.

    :param trajectory: de-normalised decoded steps (N, H, token_dim): state, action, reward, value, flag probability
        (L steps, not H, for the ``"critic"`` planner: :meth:`PlannerConfig.plan_length`)
    :param codes: code indices (N, H // L)
    :param objective: Eq. 4 of each plan (N,), with ``first_action_advantage``'s term when it is set
    :param predicted_return: the return part of the objective, without the penalty and that term (N,); Q(s, a_1) for
        the ``"critic"`` planner
    :param log_prob: log p(codes | s) under the prior (N,)
    :param candidates: per search step, (distinct candidates decoded, candidates) over all N observations
    """

    trajectory: torch.Tensor
    codes: torch.Tensor
    objective: torch.Tensor
    predicted_return: torch.Tensor
    log_prob: torch.Tensor
    candidates: list[tuple[int, int]] = field(default_factory=list)


def _uniforms(shape: tuple[int, ...], generators: list[torch.Generator], device: torch.device) -> torch.Tensor:
    """Uniform [0, 1) draws of shape (N, *shape), row j drawn from ``generators[j]`` alone."""
    if len(generators) == 1:
        return torch.rand(shape, generator=generators[0], device=device)[None]
    return torch.stack([torch.rand(shape, generator=g, device=device) for g in generators])


def sample_codes(
    log_probs: torch.Tensor, count: int, generators: list[torch.Generator], without_replacement: bool = False
) -> torch.Tensor:
    """Draw ``count`` codes for each of the (N, R, K) distributions ``log_probs`` (N, R, K); returns (N, R, count).

    With replacement this inverts the CDF with one uniform per draw (K times fewer random numbers, and no log/argmax
    over (R, count, K), than Gumbel-max); without replacement it is Gumbel top-k, one Gumbel variate per code and row.
    """
    _, rows, k = log_probs.shape
    if without_replacement:
        uniform = _uniforms((rows, k), generators, log_probs.device)
        gumbel = -torch.log(-torch.log(uniform.clamp_(1e-20, 1.0 - 1e-7)))
        return (log_probs + gumbel).topk(count, dim=-1).indices
    cdf = log_probs.float().exp().cumsum(dim=-1)
    uniform = _uniforms((rows, count), generators, log_probs.device).mul_(cdf[..., -1:])
    # right=True: a code of probability 0 owns an empty interval and is never drawn
    return torch.searchsorted(cdf, uniform, right=True).clamp_(max=k - 1)


#: Batches of distinct rows are padded (with copies of their last row) to a multiple of this: oneDNN builds a kernel
#: for every new batch shape, and a different number of distinct candidates in every plan made bf16 planning slower
#: than computing every copy (measured: 108 ms against 88 ms per decision on a trained halfcheetah model).
DISTINCT_BUCKET = 32


def _pad_to_bucket(index: torch.Tensor) -> torch.Tensor:
    """``index`` padded with copies of its last entry to a multiple of :data:`DISTINCT_BUCKET` entries."""
    missing = -len(index) % DISTINCT_BUCKET
    return torch.cat([index, index[-1:].expand(missing)]) if missing else index


def _first_of_each(ids: torch.Tensor, n_ids: int) -> torch.Tensor:
    """The first position of each of the ids 0..n_ids-1 in ``ids`` (every id occurs)."""
    positions = torch.arange(len(ids), device=ids.device)
    return torch.full((n_ids,), len(ids), dtype=torch.long, device=ids.device).scatter_reduce_(0, ids, positions, "amin")


@dataclass
class _Rows:
    """The search's rows (beams) before a step, grouped by observation (equally many per observation).

    Rows holding the same code sequence for the same observation share a sequence id (``ids``); ``id_rows`` is one row
    per id, in id order: the prior runs on those rows only and its results are gathered back.

    :param env: the observation of every row
    :param sequences: every row's codes so far (rows, t)
    :param ids: every row's sequence id
    :param id_rows: the first row of every id
    :param log_prob: log p(sequence | s) of every row
    :param ret: discounted reward sums (None before the first step)
    :param alive: whether no step so far is flagged past the episode end (None before the first step)
    :param typical: the ``"entropy"`` threshold's sums (None before the first step or under another rule)
    :param advantage: ``first_action_advantage`` times the critic's advantage of the first action (None before the
        first step or without the setting)
    """

    env: torch.Tensor
    sequences: torch.Tensor
    ids: torch.Tensor
    id_rows: torch.Tensor
    log_prob: torch.Tensor
    ret: torch.Tensor | None = None
    alive: torch.Tensor | None = None
    typical: torch.Tensor | None = None
    advantage: torch.Tensor | None = None


@dataclass
class _Candidates:
    """Every row extended by each of its sampled codes (row-major), with what scoring them gives.

    :param parent: every candidate's row
    :param codes: every candidate's new code
    :param sequences: every candidate's codes
    :param env: the observation of every candidate
    :param log_prob: log p(sequence | s) of every candidate
    :param typical: see :class:`_Rows`
    :param ids: every candidate's sequence id; candidates with one id are copies (``deduplicate``)
    :param id_candidates: the first candidate of every id, padded to :data:`DISTINCT_BUCKET`
    :param n_distinct: the number of ids
    """

    parent: torch.Tensor
    codes: torch.Tensor
    sequences: torch.Tensor
    env: torch.Tensor
    log_prob: torch.Tensor
    typical: torch.Tensor | None
    ids: torch.Tensor
    id_candidates: torch.Tensor
    n_distinct: int
    #: decoder features of the distinct candidates' new steps (len(id_candidates), L, width), set by decoding
    features: torch.Tensor | None = None
    ret: torch.Tensor | None = None
    alive: torch.Tensor | None = None
    predicted: torch.Tensor | None = None
    objective: torch.Tensor | None = None
    advantage: torch.Tensor | None = None  # see _Rows


@dataclass
class _Search:
    """What one :meth:`LatentPlanner.plan` call keeps for all its steps: sizes, inputs in the models' dtypes, caches."""

    n_envs: int
    n_codes: int
    first: int  # candidates of the first step, per observation
    beam: int  # rows kept per observation
    expansion: int  # codes sampled per row after the first step
    generators: list[torch.Generator]
    decoding: DecodingContext
    prior_observation: torch.Tensor  # normalised observations in the prior's dtype
    observation: torch.Tensor  # normalised observations in the decoder's dtype
    critic_observation: torch.Tensor  # normalised observations in float32 (the critic's dtype)
    step_discounts: torch.Tensor  # gamma^i for the L steps of a code
    log_beta: float
    prior_cache: KVCache | None
    decoder_cache: KVCache | None


@dataclass
class _Trace:
    """Per step, what following the best plan back needs: candidates' features, ids and parents, the kept candidates."""

    features: list[torch.Tensor] = field(default_factory=list)
    ids: list[torch.Tensor] = field(default_factory=list)
    parents: list[torch.Tensor] = field(default_factory=list)
    kept: list[torch.Tensor] = field(default_factory=list)
    candidates: list[tuple[int, int]] = field(default_factory=list)

    def record(self, candidates: _Candidates) -> None:
        assert candidates.features is not None
        self.features.append(candidates.features)
        self.ids.append(candidates.ids)
        self.parents.append(candidates.parent)
        self.candidates.append((candidates.n_distinct, len(candidates.parent)))


class LatentPlanner:
    """Plans with a trained VQ-VAE and prior.

    During the search only the reward, value and flag columns of the decoder's head are computed
    (:meth:`TrajectoryVQVAE.objective_head`), and no trajectory is carried along: every step keeps its candidates'
    decoder features and parents, and the best plan's steps are rebuilt at the end by following its parents (the cost of
    the search does not grow with the token size). The models offer the steps (the prior's next-code logits,
    :meth:`TrajectoryVQVAE.decode_step`); the planner only searches: each step expands the rows into candidates, decodes
    and scores them, and selects the next rows (:meth:`plan`).

    :param vqvae: the VQ-VAE (its decoder and codebook are used)
    :param prior: the prior over codes
    :param token_mean: per-column mean to de-normalise decoded tokens (token_dim,)
    :param token_std: per-column std to de-normalise decoded tokens (token_dim,)
    :param config: planner settings
    :param critic: the value critic that ``bootstrap="critic"`` and the ``"critic"`` planner plan with (on normalised
        states and actions, values in reward units)
    """

    def __init__(
        self,
        vqvae: TrajectoryVQVAE,
        prior: LatentPrior,
        token_mean: torch.Tensor,
        token_std: torch.Tensor,
        config: PlannerConfig,
        critic: ExpectileCritic | None = None,
    ) -> None:
        config.validate(vqvae.latent_step, prior.n_codes, vqvae.sequence_length)
        if config.critic_settings() and critic is None:
            raise ValueError(
                f"{', '.join(config.critic_settings())} plan with the model's value critic: expected "
                "critic=ExpectileCritic, got None"
            )
        self.vqvae, self.prior, self.config, self.critic = vqvae, prior, config, critic
        self.token_mean, self.token_std = token_mean, token_std
        # the objective's columns of the decoder head, in float32 under float32_objective (see the config)
        self.objective_head = vqvae.objective_head(token_mean, token_std, float32=config.float32_objective)

    @torch.no_grad()
    def plan(self, observation: torch.Tensor, generators: list[torch.Generator]) -> Plan:
        """Plan for N normalised observations (N, S), one generator per observation.

        Rows (beams) and candidates holding the same code sequence for the same observation are computed once
        (``deduplicate``): a trained prior is peaked, so many of the B * E draws repeat a (parent, code) pair. Every
        row keeps an id of its sequence (rows with one id are copies); the prior runs on one row per id, the decoder on
        one candidate per id, and the results are gathered back, so the search (copies in the beam included) is the
        one without de-duplication. The caches hold one entry per id.
        """
        search = self._start(observation, generators)
        rows = self._first_rows(search)
        trace = _Trace()
        for t in range(search.n_codes):
            candidates = self._expand(search, rows, t)
            self._decode(search, rows, candidates, t)
            self._score(search, rows, candidates, t)
            trace.record(candidates)
            if t == search.n_codes - 1:
                break
            rows = self._select(search, rows, candidates, trace)
        return self._best_plan(search, candidates, trace)

    # -- the steps of the search, in the order plan runs them -----------------------------------------------------------

    def _start(self, observation: torch.Tensor, generators: list[torch.Generator]) -> _Search:
        """The per-plan constants: sizes, the observations in the models' dtypes, the decoding context, empty caches."""
        config, n_envs = self.config, observation.shape[0]
        if len(generators) != n_envs:
            raise ValueError(f"expected one generator per observation ({n_envs}), got {len(generators)}")
        if config.planner == "beam":
            first, beam, expansion = config.beam_width * config.expansion, config.beam_width, config.expansion
        else:
            first, beam, expansion = config.n_samples, config.n_samples, 1
        n_codes = 1 if config.planner == "critic" else config.horizon // self.vqvae.latent_step
        device = observation.device
        autocast = torch.is_autocast_enabled(device.type)
        decoder_dtype = self.vqvae.decoder_dtype if not autocast else torch.bfloat16
        prior_dtype = self.prior.dtype if not autocast else torch.bfloat16
        return _Search(
            n_envs=n_envs,
            n_codes=n_codes,
            first=first,
            beam=beam,
            expansion=expansion,
            generators=generators,
            decoding=self.vqvae.decoding_context(observation),
            prior_observation=observation.to(prior_dtype),
            observation=observation.to(decoder_dtype),
            critic_observation=observation.float(),
            step_discounts=config.discount ** torch.arange(self.vqvae.latent_step, device=device, dtype=torch.float32),
            log_beta=math.log(config.prob_threshold),
            prior_cache=self.prior.new_cache() if config.use_cache else None,
            decoder_cache=self.vqvae.new_decoder_cache() if config.use_cache else None,
        )

    def _first_rows(self, search: _Search) -> _Rows:
        """One empty sequence per observation."""
        env = torch.arange(search.n_envs, device=search.observation.device)
        empty = torch.zeros(search.n_envs, 0, dtype=torch.long, device=env.device)
        return _Rows(env=env, sequences=empty, ids=env, id_rows=env, log_prob=torch.zeros(search.n_envs, device=env.device))

    def _expand(self, search: _Search, rows: _Rows, t: int) -> _Candidates:
        """Sample each row's next codes from the prior (B * E per observation at the first step, E per row later)."""
        config = self.config
        padded = _pad_to_bucket(rows.id_rows)
        log_probs = self._prior_log_probs(
            search.prior_observation[rows.env[padded]], rows.sequences[padded], search.prior_cache
        )[rows.ids]
        count = search.first if t == 0 else search.expansion
        sampling = torch.zeros_like(log_probs) if config.planner == "uniform" else log_probs
        n_rows = sampling.shape[0]
        codes = sample_codes(
            sampling.view(search.n_envs, n_rows // search.n_envs, -1),
            count,
            search.generators,
            config.without_replacement and count > 1,
        ).reshape(-1)
        parent = torch.arange(n_rows, device=codes.device).repeat_interleave(count)
        if config.deduplicate:
            key = rows.ids[parent] * self.prior.n_codes + codes
        else:
            key = torch.arange(len(parent), device=codes.device)
        distinct, ids = torch.unique(key, return_inverse=True)
        return _Candidates(
            parent=parent,
            codes=codes,
            sequences=torch.cat([rows.sequences[parent], codes[:, None]], dim=1),
            env=rows.env[parent],
            log_prob=rows.log_prob[parent] + log_probs[parent, codes],
            typical=self._typical_log_prob(log_probs, parent, rows.typical),
            ids=ids,
            id_candidates=_pad_to_bucket(_first_of_each(ids, len(distinct))),
            n_distinct=len(distinct),
        )

    def _decode(self, search: _Search, rows: _Rows, candidates: _Candidates, t: int) -> None:
        """Decoder features of the distinct candidates' new L steps (cached: only the new code is fed)."""
        first = candidates.id_candidates
        cache = search.decoder_cache
        if cache is None:
            features = self.vqvae.decode_step(candidates.sequences[first], search.decoding, candidates.env[first])
            candidates.features = features[:, -self.vqvae.latent_step :]
            return
        if t > 0:
            cache.reorder(rows.ids[candidates.parent[first]])  # one cache entry per distinct candidate
        new_codes = candidates.codes[first, None]
        candidates.features = self.vqvae.decode_step(new_codes, search.decoding, candidates.env[first], cache)

    def _score(self, search: _Search, rows: _Rows, candidates: _Candidates, t: int) -> None:
        """Eq. 4 of every candidate: discounted rewards, the bootstrap value and the OOD penalty."""
        assert candidates.features is not None
        config, latent_step = self.config, self.vqvae.latent_step
        if config.planner == "critic":
            self._score_first_actions(search, candidates)
            return
        new_steps = self.objective_head(candidates.features)[candidates.ids]
        ret, alive, value = self._accumulate(new_steps, t, search.step_discounts, candidates.parent, rows.ret, rows.alive)
        n_steps = (t + 1) * latent_step
        if config.bootstrap == "critic":
            # V(s_(m-1)) replaces r_(m-1) + gamma V_(m-1): ret holds gamma^(m-1) r_(m-1) (times alive) of the last step
            bootstrap = config.discount ** (n_steps - 1) * (self._critic_values(search, candidates) - new_steps[:, -1, 0])
        else:
            bootstrap = config.discount**n_steps * value
        predicted = ret + bootstrap * alive
        threshold = self._ood_threshold(t, search.n_codes, search.log_beta, candidates.typical)
        candidates.ret, candidates.alive, candidates.predicted = ret, alive, predicted
        candidates.objective = predicted + config.ood_weight * candidates.log_prob.clamp(max=threshold)
        if config.first_action_advantage:
            # a candidate's first action is its first code's: computed once at the first step, then inherited
            if t == 0:
                assert self.critic is not None
                # V(s) is one number per observation: it shifts the objective (reads as an advantage), not the ranking
                value = self.critic.value(search.critic_observation)[candidates.env]
                q_value = self._first_action_values(search, candidates)
                candidates.advantage = config.first_action_advantage * (q_value - value)
            else:
                assert rows.advantage is not None
                candidates.advantage = rows.advantage[candidates.parent]
            candidates.objective = candidates.objective + candidates.advantage

    def _first_action_values(self, search: _Search, candidates: _Candidates) -> torch.Tensor:
        """The critic's Q(s, a_1) of every first-step candidate's decoded first action (once per distinct candidate)."""
        assert self.critic is not None and candidates.features is not None
        env = candidates.env[candidates.id_candidates]
        steps = self.vqvae.features_to_steps(candidates.features[:, :1], search.observation[env])
        q_value = self.critic.action_value(search.critic_observation[env], steps[:, 0, self.vqvae.layout.action].float())
        return q_value[candidates.ids]

    def _score_first_actions(self, search: _Search, candidates: _Candidates) -> None:
        """The ``"critic"`` planner's score of first codes: Q(s, a_1) of the decoded first action, plus the penalty."""
        q_value = self._first_action_values(search, candidates)
        threshold = self._ood_threshold(0, 1, search.log_beta, candidates.typical)
        candidates.ret, candidates.alive, candidates.predicted = q_value, torch.ones_like(q_value), q_value
        candidates.objective = q_value + self.config.ood_weight * candidates.log_prob.clamp(max=threshold)

    def _select(self, search: _Search, rows: _Rows, candidates: _Candidates, trace: _Trace) -> _Rows:
        """Keep the best ``beam`` candidates of every observation as the next rows; reorder the caches to match."""
        assert candidates.objective is not None and candidates.ret is not None and candidates.alive is not None
        per_env = candidates.objective.view(search.n_envs, -1)
        keep = per_env.topk(min(search.beam, per_env.shape[1]), dim=1).indices
        env_index = torch.arange(search.n_envs, device=keep.device)
        selected = (keep + env_index[:, None] * per_env.shape[1]).reshape(-1)
        trace.kept.append(selected)
        # the kept candidates become the rows; their distinct sequences get the ids 0, 1, ... in candidate-id order
        kept_ids, row_ids = torch.unique(candidates.ids[selected], return_inverse=True)
        id_rows = _first_of_each(row_ids, len(kept_ids))
        if search.prior_cache is not None:
            # the prior has read the parents' codes, not the new ones yet: each new id takes its parent's entry
            search.prior_cache.reorder(rows.ids[candidates.parent[selected[_pad_to_bucket(id_rows)]]])
        if search.decoder_cache is not None:
            search.decoder_cache.reorder(kept_ids)  # the decoder has read the new codes: one entry per distinct candidate
        return _Rows(
            env=candidates.env[selected],
            sequences=candidates.sequences[selected],
            ids=row_ids,
            id_rows=id_rows,
            log_prob=candidates.log_prob[selected],
            ret=candidates.ret[selected],
            alive=candidates.alive[selected],
            typical=candidates.typical[selected] if candidates.typical is not None else None,
            advantage=candidates.advantage[selected] if candidates.advantage is not None else None,
        )

    def _best_plan(self, search: _Search, candidates: _Candidates, trace: _Trace) -> Plan:
        """The best last-step candidate of every observation, its steps rebuilt by following its parents back."""
        assert candidates.objective is not None and candidates.predicted is not None
        objective = candidates.objective
        env_index = torch.arange(search.n_envs, device=objective.device)
        best = objective.view(search.n_envs, -1).argmax(1) + env_index * (len(objective) // search.n_envs)
        trajectory = self._steps(self._backtrack(trace, best), search.observation)
        if self.config.first_action_average > 1:
            trajectory[:, 0, self.vqvae.layout.action] = self._mean_first_action(search, candidates)
        return Plan(
            trajectory,
            candidates.sequences[best],
            objective[best],
            candidates.predicted[best],
            candidates.log_prob[best],
            trace.candidates,
        )

    def _mean_first_action(self, search: _Search, candidates: _Candidates) -> torch.Tensor:
        """The mean first action (N, A) of every observation's ``first_action_average`` best distinct first codes.

        A first code ranks by the best objective among the last-step candidates that start with it. The decoder is
        causal, so a first action depends on s and z_1 alone: each chosen code is decoded once, on its own.
        """
        assert candidates.objective is not None
        n_envs, n_codes = search.n_envs, self.prior.n_codes
        objective = candidates.objective.view(n_envs, -1).clamp(min=torch.finfo(torch.float32).min)
        first_codes = candidates.sequences[:, 0].view(n_envs, -1)
        best_per_code = torch.full((n_envs, n_codes), -math.inf, device=objective.device)
        best_per_code.scatter_reduce_(1, first_codes, objective.float(), reduce="amax")
        k = min(self.config.first_action_average, n_codes)
        top = best_per_code.topk(k, dim=1)
        present = torch.isfinite(top.values).float()[..., None]  # fewer than k distinct first codes: the ones there are
        env = torch.arange(n_envs, device=objective.device).repeat_interleave(k)
        features = self.vqvae.decode_step(top.indices.reshape(-1, 1), search.decoding, env)[:, :1]
        actions = self._steps(features, search.observation[env])[:, 0, self.vqvae.layout.action].view(n_envs, k, -1)
        return (actions * present).sum(dim=1) / present.sum(dim=1)

    def _backtrack(self, trace: _Trace, best: torch.Tensor) -> torch.Tensor:
        """Decoder features (N, H, width) of the last-step candidates ``best``, from their parents' recorded features."""
        chain, candidate = [], best
        for t in range(len(trace.features) - 1, -1, -1):
            chain.append(trace.features[t][trace.ids[t][candidate]])
            if t > 0:
                candidate = trace.kept[t - 1][trace.parents[t][candidate]]
        return torch.cat(chain[::-1], dim=1)

    def _steps(self, features: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """De-normalised decoded steps (N, H, token_dim) of decoder features, the flag as a probability."""
        steps = self.vqvae.features_to_steps(features, observation).float()
        flag = self.vqvae.layout.flag_column
        steps = torch.cat([steps[..., :flag], torch.sigmoid(steps[..., flag : flag + 1])], dim=-1)
        return steps * self.token_std + self.token_mean

    def _critic_values(self, search: _Search, candidates: _Candidates) -> torch.Tensor:
        """The critic's V at every candidate's last decoded state (computed once per distinct candidate)."""
        assert self.critic is not None and candidates.features is not None
        first = candidates.id_candidates
        last = self.vqvae.features_to_steps(candidates.features[:, -1:], search.observation[candidates.env[first]])
        return self.critic.value(last[:, 0, self.vqvae.layout.observation].float())[candidates.ids]

    # -- the prior and the objective's parts ----------------------------------------------------------------------------

    def _prior_log_probs(self, observation: torch.Tensor, sequences: torch.Tensor, cache: KVCache | None) -> torch.Tensor:
        """log p(next code | sequence, s) for every row; the cache (when used) already holds all but the last code."""
        if cache is None:
            logits = self.prior.logits(observation, sequences)[:, -1]
        else:
            new = sequences[:, -1:] if sequences.shape[1] else None
            logits = self.prior.logits(observation, new, cache)[:, -1]
        return F.log_softmax(logits.float(), dim=-1)

    def _typical_log_prob(
        self, log_probs: torch.Tensor, parent: torch.Tensor, typical: torch.Tensor | None
    ) -> torch.Tensor | None:
        """For the ``"entropy"`` threshold: the candidates' sums of -H over the prior distributions of their codes.

        :param log_probs: the rows' next-code log-probabilities (rows, K)
        :param parent: every candidate's row
        :param typical: the rows' sums so far (None at the first step)
        """
        if self.config.ood_threshold != "entropy":
            return None
        # clamp: a code of probability 0 (log -inf) adds 0 * (large negative) = 0, not nan
        negative_entropy = (log_probs.exp() * log_probs.clamp(min=-1e4)).sum(-1)
        return negative_entropy[parent] if typical is None else typical[parent] + negative_entropy[parent]

    def _ood_threshold(self, t: int, n_codes: int, log_beta: float, typical: torch.Tensor | None) -> torch.Tensor | float:
        """The penalty's threshold after code t (0-based) of n_codes, per :data:`OOD_THRESHOLDS`."""
        rule = self.config.ood_threshold
        if rule == "none":
            return 0.0  # ln p <= 0: the clamp keeps every log-probability
        if rule == "horizon":
            return n_codes * log_beta
        if rule == "entropy":
            assert typical is not None
            return typical + (t + 1) * log_beta
        return (t + 1) * log_beta

    def _accumulate(
        self,
        new_steps: torch.Tensor,
        t: int,
        step_discounts: torch.Tensor,
        parent: torch.Tensor,
        ret: torch.Tensor | None,
        alive: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Extend the parents' discounted reward sums and alive flags with the new steps' (reward, value, flag).

        :return: the candidates' discounted reward sums, alive flags after their last step, and last values
        """
        latent_step = self.vqvae.latent_step
        parent_alive = alive[parent] if alive is not None else torch.ones(len(new_steps), device=new_steps.device)
        step_alive = parent_alive[:, None] * (new_steps[..., 2] < 0.5).float().cumprod(dim=1)
        rewards = new_steps[..., 0] * step_alive * step_discounts
        new_ret = self.config.discount ** (t * latent_step) * rewards.sum(1)
        if ret is not None:
            new_ret = ret[parent] + new_ret
        return new_ret, step_alive[:, -1], new_steps[:, -1, 1]
