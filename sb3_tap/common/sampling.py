"""Minibatch sampling (uniform, or weighted per sample) from arrays held on the training device."""

from __future__ import annotations

import numpy as np
import torch


class ArraySampler:
    """Samples minibatches from a dict of equally long arrays, moved once to ``device``.

    Without ``window_starts`` a batch holds ``batch_size`` random rows of every array (transitions). With it, a batch
    holds ``batch_size`` windows of ``window_length`` consecutive rows, each starting at a random entry of
    ``window_starts`` (trajectory windows for sequence models), so every array comes out as ``(batch, window, ...)``.

    :param arrays: name -> array, all with the same first dimension
    :param device: where the arrays live and batches are produced
    :param window_starts: rows at which windows may start, or ``None`` for row sampling
    :param window_length: rows per window
    :param weights: relative sampling weight of every sample (row, or window start), non-negative with a positive sum;
        ``None`` draws uniformly (with the same random draws as before weights existed)
    """

    def __init__(
        self,
        arrays: dict[str, np.ndarray],
        device: torch.device | str,
        window_starts: np.ndarray | None = None,
        window_length: int = 1,
        weights: np.ndarray | None = None,
    ) -> None:
        lengths = {name: len(array) for name, array in arrays.items()}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"all arrays must have the same length, got {lengths}")
        self.device = torch.device(device)
        self.arrays = {name: torch.as_tensor(np.asarray(array), device=self.device) for name, array in arrays.items()}
        n_rows = next(iter(lengths.values()))
        if window_starts is not None:
            window_starts = np.asarray(window_starts, dtype=np.int64)
            if len(window_starts) and window_starts.max() + window_length > n_rows:
                raise ValueError(f"windows of {window_length} rows starting up to {window_starts.max()} exceed {n_rows} rows")
            self.starts: torch.Tensor | None = torch.as_tensor(window_starts, device=self.device)
            self.offsets = torch.arange(window_length, device=self.device)
            self.n_samples = len(window_starts)
        else:
            self.starts = None
            self.n_samples = n_rows
        if self.n_samples == 0:
            raise ValueError("cannot sample from an empty dataset")
        self.weights: np.ndarray | None = None
        self._cumulative: torch.Tensor | None = None
        if weights is not None:
            weights = np.asarray(weights, dtype=np.float64).reshape(-1)
            if len(weights) != self.n_samples:
                raise ValueError(f"expected one weight per sample ({self.n_samples}), got {len(weights)}")
            if not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0:
                raise ValueError("weights must be finite and non-negative with a positive sum")
            self.weights = weights
            # Inverse-CDF sampling: torch.multinomial is limited to 2**24 categories, datasets can hold more windows.
            self._cumulative = torch.as_tensor(np.cumsum(weights), device=self.device)

    def __len__(self) -> int:
        return self.n_samples

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Draw ``batch_size`` samples with replacement, uniformly or in proportion to ``weights``."""
        if self._cumulative is None:
            index = torch.randint(self.n_samples, (batch_size,), device=self.device, generator=generator)
        else:
            total = self._cumulative[-1]
            uniform = torch.rand(batch_size, dtype=torch.float64, device=self.device, generator=generator) * total
            # right=True skips zero-weight samples (equal cumulative sums); the clamp guards u * total rounding to total.
            index = torch.searchsorted(self._cumulative, uniform, right=True).clamp_(max=self.n_samples - 1)
        if self.starts is not None:
            index = self.starts[index, None] + self.offsets
        return {name: array[index] for name, array in self.arrays.items()}
