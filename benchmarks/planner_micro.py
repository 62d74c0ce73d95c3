"""Micro-benchmarks behind the design choices of ``sb3_tap/common/transformer.py`` (cited in benchmarks/NOTES.md).

    python benchmarks/planner_micro.py            # writes benchmarks/results/planner_micro.md

Each line times one alternative on the shapes of TAP's planner at width 128 (4 heads of 32, beam 64 x expansion 4 =
256 candidates, 3 steps per code, at most 15 decoder positions) or of TAP's training step (batch 128, 24 steps), with
one torch thread, median microseconds over a few hundred calls after warm-up. The machine is shared: compare lines of
one run, not runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F

RESULTS = Path(__file__).parent / "results"


def median_us(function: Callable[[], object], repeats: int = 300, warmup: int = 20) -> float:
    for _ in range(warmup):
        function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    times.sort()
    return 1e6 * times[len(times) // 2]


def cache_gather() -> list[tuple[str, float]]:
    """Beam reorder of one layer's keys: contiguous (batch, heads, length, dim) vs a strided preallocated buffer."""
    batch, heads, length, dim, capacity = 256, 4, 12, 32, 24
    index = torch.randint(batch, (batch,))
    contiguous = torch.randn(batch, heads, length, dim)
    buffer = torch.randn(batch, heads, capacity, dim)
    return [
        ("reorder contiguous cache (index_select)", median_us(lambda: contiguous.index_select(0, index))),
        ("reorder preallocated buffer, filled part", median_us(lambda: buffer[:, :, :length].index_select(0, index))),
        ("reorder preallocated buffer, whole", median_us(lambda: buffer.index_select(0, index))),
    ]


def short_softmax() -> list[tuple[str, float]]:
    """torch's softmax over a short last dimension against max/exp/sum in place."""
    rows = []
    for keys in (6, 15, 24):
        scores = torch.randn(256, 12, keys)

        def manual(scores: torch.Tensor = scores) -> torch.Tensor:
            x = scores - scores.amax(dim=-1, keepdim=True)
            x.exp_()
            return x.div_(x.sum(dim=-1, keepdim=True))

        rows.append((f"softmax over {keys} keys: torch.softmax", median_us(lambda s=scores: s.softmax(-1))))
        half = scores.bfloat16()
        rows.append((f"softmax over {keys} keys: torch.softmax in bf16", median_us(lambda s=half: s.softmax(-1))))
        rows.append((f"softmax over {keys} keys: amax/exp/sum in place", median_us(manual)))
    return rows


def inference_attention() -> list[tuple[str, float]]:
    """Planner attention (256 candidates' 3 queries over 12 keys): plain batched matmuls vs fused SDPA, fp32 and bf16."""
    rows = []
    q, k, v = (torch.randn(256, 4, n, 32) for n in (3, 12, 12))
    mask = torch.ones(3, 12, dtype=torch.bool).tril(diagonal=9)
    bias = torch.zeros(3, 12).masked_fill_(~mask, float("-inf"))

    def plain(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, masked: bool = True) -> torch.Tensor:
        q, k, v = (t.float().reshape(-1, t.shape[-2], 32) for t in (q, k, v))
        if masked:
            scores = torch.baddbmm(bias, q, k.transpose(1, 2), alpha=32**-0.5)
        else:
            scores = torch.bmm(q, k.transpose(1, 2)).mul_(32**-0.5)
        return torch.bmm(scores.softmax(-1), v)

    for dtype in (torch.float32, torch.bfloat16):
        qkv = (q.to(dtype), k.to(dtype), v.to(dtype))
        name = str(dtype).split(".")[1]
        rows.append((f"attention {name}: plain float32 batched matmuls", median_us(lambda t=qkv: plain(*t))))
        fused = median_us(lambda t=qkv: F.scaled_dot_product_attention(*t, attn_mask=mask))
        rows.append((f"attention {name}: fused SDPA", fused))
    # the Trajectory Transformer's decoding: one query per beam over a long window of cached keys
    for keys in (16, 64, 256):
        one = (torch.randn(64, 4, 1, 32), torch.randn(64, 4, keys, 32), torch.randn(64, 4, keys, 32))
        plain_time = median_us(lambda t=one: plain(*t, masked=False))
        fused_time = median_us(lambda t=one: F.scaled_dot_product_attention(*t))
        rows.append((f"attention 1 query over {keys} keys fp32: plain", plain_time))
        rows.append((f"attention 1 query over {keys} keys fp32: fused SDPA", fused_time))
    return rows


def training_attention() -> list[tuple[str, float]]:
    """Training attention (batch 128, 4 heads of 32, 24 steps, causal), forward + backward: plain matmuls vs fused SDPA."""
    rows = []
    causal = torch.ones(24, 24, dtype=torch.bool).tril()
    for dtype in (torch.float32, torch.bfloat16):
        q, k, v = (torch.randn(128, 4, 24, 32, dtype=dtype, requires_grad=True) for _ in range(3))

        def plain(q: torch.Tensor = q, k: torch.Tensor = k, v: torch.Tensor = v) -> None:
            scores = (q @ k.transpose(-2, -1)) * 32**-0.5
            (scores.masked_fill(~causal, float("-inf")).softmax(-1) @ v).sum().backward()

        def fused(q: torch.Tensor = q, k: torch.Tensor = k, v: torch.Tensor = v) -> None:
            F.scaled_dot_product_attention(q, k, v, is_causal=True).sum().backward()

        name = str(dtype).split(".")[1]
        rows.append((f"training attention fwd+bwd {name}: plain matmuls", median_us(plain, repeats=50)))
        rows.append((f"training attention fwd+bwd {name}: fused SDPA", median_us(fused, repeats=50)))
    return rows


def packed_linear() -> list[tuple[str, float]]:
    """A bf16 linear of the planner's decoder (768 rows, 128 -> 384): F.linear against the oneDNN-packed weight."""
    from sb3_tap.common.transformer import PackedLinear, _packed_linears_available

    rows = []
    for n_rows in (64, 768):
        x = torch.randn(n_rows, 128, dtype=torch.bfloat16)
        linear = torch.nn.Linear(128, 384).to(torch.bfloat16)
        rows.append((f"bf16 linear {n_rows} x 128 -> 384: F.linear", median_us(lambda x=x, m=linear: m(x))))
        if _packed_linears_available():
            packed = PackedLinear(linear)
            rows.append((f"bf16 linear {n_rows} x 128 -> 384: packed weight", median_us(lambda x=x, m=packed: m(x))))
    return rows


def layer_norm() -> list[tuple[str, float]]:
    rows = []
    for dtype in (torch.float32, torch.bfloat16):
        x = torch.randn(256, 3, 128, dtype=dtype)
        norm = torch.nn.LayerNorm(128).to(dtype)
        rows.append((f"LayerNorm of 768 x 128 {str(dtype).split('.')[1]}", median_us(lambda x=x, n=norm: n(x))))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", type=Path, default=RESULTS / "planner_micro.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows: list[tuple[str, float]] = []
    with torch.inference_mode():
        for group in (cache_gather, short_softmax, inference_attention, packed_linear, layer_norm):
            rows += group()
    rows += training_attention()
    lines = [
        "# Planner micro-benchmarks",
        "",
        f"`python benchmarks/planner_micro.py`; torch {torch.__version__}, 1 thread, Python {platform.python_version()}, "
        f"1-min load {os.getloadavg()[0]:.2f} at write time (2 shared cores: compare lines of this run only).",
        "",
        "| operation | median (us) |",
        "|---|---|",
    ]
    lines += [f"| {name} | {value:.0f} |" for name, value in rows]
    args.output.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
