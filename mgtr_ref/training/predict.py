"""Running a trained model: the project's ``Predictions`` for samples or scenarios, and a run
scored on a test split.

``predict_samples`` batches samples already made (for instance read from the cache) through
``MGTR.predict``; ``predict_scenarios`` makes the samples of scenarios first.
``score_run(checkpoint, samples, scenarios)`` writes a run's ``test_predictions.npz`` and
``test_metrics.json`` beside its checkpoint (the official metrics: averages, per type and
horizon, and the number of scored agents per group).

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.model.mgtr import MGTR
from mgtr_ref.predictions import Predictions
from mgtr_ref.runtime import autocast, resolve_precision
from mgtr_ref.utils import atomic_file


def predict_samples(model: MGTR, samples, batch_size: int = 16, precision: str = "fp32",
                    transform=None) -> Predictions | None:
    """``predict_scenarios`` on samples already made (for instance from the cache); None
    for no samples. ``transform(batch) -> batch``, if given, changes each batch before the
    model sees it (``mgtr_ref.diagnostics.without`` removes a kind of token)."""
    cfg = model.config.inputs
    device = next(model.parameters()).device
    chosen = resolve_precision(precision, device)
    was_training = model.training
    model.eval()
    with autocast(chosen, device):
        batches = (collate(samples[i: i + batch_size], cfg).to(device)
                   for i in range(0, len(samples), batch_size))  # none for no samples
        parts = [model.predict(transform(b) if transform else b) for b in batches]
    model.train(was_training)
    return concatenate_predictions(parts)


def concatenate_predictions(parts: list[Predictions | None]) -> Predictions | None:
    """The rows of ``parts`` in order (``None`` parts, and an all-``None`` list, skipped)."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return None
    return Predictions(np.concatenate([p.scenario_id for p in parts]),
                       np.concatenate([p.track_id for p in parts]),
                       np.concatenate([p.trajectory for p in parts]),
                       np.concatenate([p.score for p in parts]),
                       track_index=np.concatenate([p.track_index for p in parts]))


def predict_scenarios(model: MGTR, scenarios, batch_size: int = 16,
                      precision: str = "fp32") -> Predictions:
    """6 world-frame trajectories per agent to predict of every scenario, with probabilities
    (``precision`` as in ``train``). A ``ValueError`` if no scenario has an agent to
    predict."""
    cfg = model.config.inputs
    samples = [s for scenario in scenarios for s in scene_samples(scenario, cfg)]
    if not samples:
        raise ValueError(f"none of the {len(scenarios)} scenario(s) has an agent to predict "
                         "(their tracks_to_predict are empty)")
    return predict_samples(model, samples, batch_size, precision)


def score_run(checkpoint: Path, samples, scenarios, precision: str = "fp32",
              device: str = "cpu") -> None:
    """Predict ``samples`` (the agents of ``scenarios``) with ``checkpoint`` and write the
    run's ``test_predictions.npz`` and ``test_metrics.json`` beside it."""
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training.checkpoints import load_checkpoint

    model = load_checkpoint(checkpoint, device)
    predictions = predict_samples(model, samples, precision=precision)
    write_scores(Path(checkpoint).parent, predictions,
                 evaluate_predictions(scenarios, predictions))


def write_scores(run_dir: Path, predictions: Predictions, metrics) -> None:
    """``test_predictions.npz`` and ``test_metrics.json`` (averages, the official per-type and
    per-horizon table, scored agents per group) into ``run_dir``."""
    from mgtr_ref.metrics.config import METRICS

    run_dir.mkdir(parents=True, exist_ok=True)
    predictions.save(run_dir / "test_predictions.npz")
    scores = {"average": {m: metrics.average(m) for m in METRICS},
              "by_type_and_horizon": metrics.official_dict(),
              "num_groups": [int(n) for n in metrics.num_groups]}
    with atomic_file(run_dir / "test_metrics.json") as fh:
        fh.write((json.dumps(scores, indent=1, allow_nan=False) + "\n").encode())
