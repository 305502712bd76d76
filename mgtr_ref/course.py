"""What every notebook of the course starts with, so that it runs the same on any laptop.

    from mgtr_ref.course import HANDMADE, TOWN, setup
    rng = setup()          # 2 torch threads, every generator seeded with 0

``setup`` pins what the notebooks' outputs depend on: the number of torch threads (CPU kernels
split their sums by thread, so the same training on 1, 2 or 8 threads ends a little apart, and
the committed outputs of notebooks 08, 09 and 09b were made with 2) and the seeds of Python,
NumPy and PyTorch. The data paths come from the package's own place in the repository, not
from the working directory, so a notebook opened from any folder finds them.

``one_page_inputs`` writes the sample town as the standalone one-page model
(``mgtr_ref.one_page``) reads it: the package's padded batch of every target and the K-means
intention goals, as plain arrays (``ONE_PAGE_INPUTS``, shipped).

Deviations from the paper: none (teaching material).
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from mgtr_ref.utils import atomic_file, seed_everything

ROOT = Path(__file__).resolve().parents[1]                  # the repository
DATA = ROOT / "data_samples"
HANDMADE = DATA / "handmade_intersection.tfrecord"          # the hand-made crossroads
TOWN = DATA / "town" / "samples.tfrecord-00000-of-00001"    # 16 sample-town scenes
RESULTS = ROOT / "book" / "results"                         # committed Table III runs
ONE_PAGE_INPUTS = DATA / "town" / "one_page_inputs.npz"     # the one-page model's town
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


def one_page_inputs(files=(TOWN,), path=None) -> dict[str, np.ndarray]:
    """The scenes of ``files`` as ``mgtr_ref.one_page`` reads them: every field of the
    package's ``collate`` of all their targets' samples under the ``tiny`` preset (one padded
    batch), its 8 K-means goals per type (``goals``, (3, K, 2)) and the scenario ids.
    Written to ``path`` (``.npz``, compressed, atomically) when given."""
    from mgtr_ref.inputs.sample import collate, scene_samples
    from mgtr_ref.model.intention_goals import endpoints_by_type
    from mgtr_ref.model.mgtr import tiny
    from mgtr_ref.training import read_all
    from mgtr_ref.training.data import goals_from

    config = tiny()
    scenes = read_all(files)
    samples = [s for scene in scenes for s in scene_samples(scene, config.inputs)]
    batch = collate(samples, config.inputs)
    arrays = {f.name: getattr(batch, f.name).numpy() for f in fields(batch)
              if isinstance(getattr(batch, f.name), torch.Tensor)}
    arrays["goals"] = goals_from(config, endpoints_by_type(scenes), say=print)
    arrays["scenario_id"] = np.array(batch.scenario_id)
    if path is not None:
        with atomic_file(path) as fh:
            np.savez_compressed(fh, **arrays)
    return arrays
