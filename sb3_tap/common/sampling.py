"""Uniform minibatch sampling from arrays held on the training device."""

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
    """

    def __init__(
        self,
        arrays: dict[str, np.ndarray],
        device: torch.device | str,
        window_starts: np.ndarray | None = None,
        window_length: int = 1,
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

    def __len__(self) -> int:
        return self.n_samples

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Draw ``batch_size`` samples uniformly with replacement."""
        index = torch.randint(self.n_samples, (batch_size,), device=self.device, generator=generator)
        if self.starts is not None:
            index = self.starts[index, None] + self.offsets
        return {name: array[index] for name, array in self.arrays.items()}
