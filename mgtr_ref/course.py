"""What every notebook of the course starts with, so that it runs the same on any laptop.

    from mgtr_ref.course import HANDMADE, TOWN, setup
    rng = setup()          # 2 torch threads, every generator seeded with 0

``setup`` pins what the notebooks' outputs depend on: the number of torch threads (CPU kernels
split their sums by thread, so the same training on 1, 2 or 8 threads ends a little apart, and
the committed outputs of notebooks 08, 09 and 09b were made with 2) and the seeds of Python,
NumPy and PyTorch. The data paths come from the package's own place in the repository, not
from the working directory, so a notebook opened from any folder finds them.

Deviations from the paper: none (teaching material).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mgtr_ref.utils import seed_everything

ROOT = Path(__file__).resolve().parents[1]                  # the repository
DATA = ROOT / "data_samples"
HANDMADE = DATA / "handmade_intersection.tfrecord"          # the hand-made crossroads
TOWN = DATA / "town" / "samples.tfrecord-00000-of-00001"    # 16 sample-town scenes
RESULTS = ROOT / "book" / "results"                         # committed Table III runs
THREADS = 2                                                 # what the outputs were made with


def setup(seed: int = 0, threads: int = THREADS) -> np.random.Generator:
    """Pin torch's threads, seed Python, NumPy and PyTorch, check the data is there, and say
    so; returns a NumPy generator seeded with ``seed``."""
    if not TOWN.exists() or not HANDMADE.exists():
        raise FileNotFoundError(f"{DATA}: the course reads the repository's data_samples; "
                                "install the package from a clone (pip install -e .)")
    torch.set_num_threads(threads)
    rng = seed_everything(seed)
    print(f"course setup: {threads} torch threads, seed {seed}, data_samples found")
    return rng
