"""One optimiser update, the sequence every algorithm's ``train_step`` repeats: zero the gradients, back-propagate the
loss, optionally clip the gradient norm, step.

Kept apart from the algorithms so that each of their named updates (``_update_critic``, ``_update_actor``, ...) says
only what it optimises, and so that every algorithm zeroes gradients the same way (``set_to_none=True``: the next
backward allocates them fresh instead of adding into zeros).
"""

from __future__ import annotations

from typing import overload

import torch
from torch import nn


@overload
def gradient_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None: ...


@overload
def gradient_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, *, clip: nn.Module, max_grad_norm: float
) -> torch.Tensor: ...


def gradient_step(
    optimizer: torch.optim.Optimizer,
    loss: torch.Tensor,
    *,
    clip: nn.Module | None = None,
    max_grad_norm: float | None = None,
) -> torch.Tensor | None:
    """Minimise ``loss`` by one step of ``optimizer``.

    :param optimizer: the optimiser of the parameters ``loss`` is to train
    :param loss: a scalar loss
    :param clip: clip the gradient norm of this module's parameters before the step (with ``max_grad_norm``)
    :param max_grad_norm: the largest gradient norm kept (with ``clip``)
    :return: the total gradient norm of ``clip``'s parameters before clipping (to log it), None without ``clip``
    :raises ValueError: when only one of ``clip`` and ``max_grad_norm`` is given
    """
    if (clip is None) != (max_grad_norm is None):
        raise ValueError(
            "clip and max_grad_norm go together: expected both or neither, got "
            f"clip={type(clip).__name__ if clip is not None else None}, max_grad_norm={max_grad_norm}"
        )
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    grad_norm = None
    if clip is not None and max_grad_norm is not None:  # both or neither, checked above
        grad_norm = torch.nn.utils.clip_grad_norm_(clip.parameters(), max_grad_norm)
    optimizer.step()
    return grad_norm
