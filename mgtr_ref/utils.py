"""Small helpers shared by notebooks, tests and commands.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import random

import numpy as np
import torch


def seed_everything(seed: int = 0) -> np.random.Generator:
    """Seed Python, NumPy and PyTorch (CPU and CUDA); returns a NumPy generator with ``seed``.

    Together with ``torch.use_deterministic_algorithms`` where a caller needs it, a fixed seed
    gives the same scenes, weights and numbers on the CPU.
    """
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # also seeds every CUDA device
    return np.random.default_rng(seed)
