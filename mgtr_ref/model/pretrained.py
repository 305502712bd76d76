"""The shipped pretrained MGTR: the full model (all of Table III's rows' ideas) of an ablation
protocol, weights only, with a JSON of where it came from and how it scores.

``load_checkpoint("pretrained")`` (and ``--checkpoint pretrained`` on the command line) loads
``weights/mgtr_small.pt``; ``"pretrained-baseline"`` loads the same protocol's Table III
baseline (``weights/mgtr_small_baseline.pt``, for comparisons such as notebook 12's).
``provenance(name)`` returns ``weights/<file>.json``: the protocol,
the run, the command and git commit that trained it, its file's SHA-256, and its test metrics
beside constant velocity's on held-out towns. Our data is simulated, so, unlike weights trained
on WOMD, these can be shipped. ``mgtr_ref.training.export_weights(run_checkpoint, about)`` writes
both files from a training run's ``last.pt`` (the optimiser and RNG states left out).

Taught in notebook 12 (``notebooks/12_qualitative.ipynb``).

Deviations from the paper: the paper ships no weights; these are the ``small`` preset's
(deviation 44), not the paper's model.
"""
from __future__ import annotations

import json
from pathlib import Path

FOLDER = Path(__file__).parent / "weights"
SHIPPED = {"pretrained": FOLDER / "mgtr_small.pt",
           "pretrained-baseline": FOLDER / "mgtr_small_baseline.pt"}
WEIGHTS = SHIPPED["pretrained"]


def checkpoint_path(checkpoint) -> Path:
    """A shipped name (``SHIPPED``) -> its weights file; anything else is a path."""
    if str(checkpoint) in SHIPPED:
        path = SHIPPED[str(checkpoint)]
        if not path.exists():
            raise FileNotFoundError(f"{path}: the {checkpoint} weights are not installed")
        return path
    return Path(checkpoint)


def provenance(name: str = "pretrained") -> dict:
    """Where shipped weights come from and how they score (module docstring)."""
    path = checkpoint_path(name)
    return json.loads(path.with_name(path.name + ".json").read_text())
