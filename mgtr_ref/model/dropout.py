"""Dropout with a cheaper mask on CPU (not in the paper; the model's layers use it as MTR's).

Dropout (Srivastava et al. 2014) zeroes each element of ``x`` with probability ``p`` while
training and scales the survivors so that the expectation is unchanged:

.. math:: \\mathrm{drop}(x)_i = x_i\\, m_i / (1 - p), \\qquad m_i \\sim \\mathrm{Bernoulli}(1 - p)

``torch.nn.Dropout`` draws each ``m_i`` from its own 32-bit random number, and on 2 CPU cores
that draw cost more than the matrix products of the layer it sits in (about 6 ns an element;
a fifth of a ``laptop`` training step went to ``bernoulli_``). ``Dropout`` here draws 64-bit
random words and reads each as four 16-bit integers ``u``, keeping an element when
``u ≥ round(p·2^16)`` (written for signed integers below): one random word serves four
elements, about 4× cheaper per element. ``p`` is so rounded to a multiple of 2^-16 (0.1 becomes
0.100006), which no training can tell apart. On other devices (CUDA) it is ``nn.Dropout``,
whose fused kernel is already cheap. Like ``nn.Dropout`` it draws from torch's global
generator, so ``torch.manual_seed`` fixes the masks, and it is the identity in ``eval()``.

Deviations from the paper: none (the paper does not mention dropout; the 2^-16 rounding of
``p`` is ours and is written in ``book/deviations.md``).
"""
from __future__ import annotations

import torch
from torch import nn

LEVELS = 1 << 16  # values of one 16-bit draw


def keep_mask(like: torch.Tensor, p: float) -> torch.Tensor:
    """A tensor shaped and typed as ``like``: ``1/(1-p)`` where kept, 0 where dropped."""
    n = like.numel()
    words = torch.empty((n + 3) // 4, dtype=torch.int64, device=like.device)
    draws = words.random_(-2 ** 63, None).view(torch.int16)[:n].view(like.shape)  # uniform
    threshold = round(p * LEVELS) - LEVELS // 2          # P(draw < threshold) = p, rounded
    kept, dropped = (torch.full((), v, dtype=like.dtype, device=like.device)
                     for v in (1.0 / (1.0 - p), 0.0))
    return torch.where(draws >= threshold, kept, dropped)                 # like's shape


class Dropout(nn.Module):
    """``nn.Dropout(p)`` with the mask of ``keep_mask`` on CPU (module docstring)."""

    def __init__(self, p: float):
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise ValueError(f"dropout probability must be in [0, 1), got {p}")
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        if x.device.type != "cpu":
            return nn.functional.dropout(x, self.p, training=True)
        return x * keep_mask(x, self.p)

    def extra_repr(self) -> str:
        return f"p={self.p}"
