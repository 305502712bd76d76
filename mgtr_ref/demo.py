"""The first thing to run: the pretrained model predicting sample-town scenes, its official
metrics beside constant velocity's, and pictures with the LiDAR, the map and the six modes.

    mgtr-ref demo --data data_samples/town --out runs/demo

``demo(model, scenarios, out, pictures)`` predicts every track to predict, scores the model
and the constant-velocity baseline (``mgtr_ref.baselines``) with the official metrics, writes
``out/<scenario id>.png`` for the first ``pictures`` scenes (zoomed to the agents to predict; the
id made a safe file name, ``mgtr_ref.viz.picture_paths``) and
``out/predictions.npz``, and returns the two results.

Taught in notebook 12 (``notebooks/12_qualitative.ipynb``).

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

SHOWN = ("mAP", "SoftmAP", "minADE", "minFDE", "MissRate")


def predictions_by_track(scenario, predictions) -> dict:
    """``draw_predictions``' dict for one scene: track index -> (trajectories, scores)."""
    index_of = {int(t): i for i, t in enumerate(scenario.tracks.ids)}
    rows = np.flatnonzero(predictions.scenario_id == scenario.scenario_id)
    return {index_of[int(predictions.track_id[r])]:
            (predictions.trajectory[r], predictions.score[r]) for r in rows}


def comparison_table(results: dict) -> str:
    """One line per model: the averaged metrics, then mAP per type."""
    header = f"{'':<20}" + "".join(f"{m:>10}" for m in SHOWN) + f"{'mAP veh/ped/cyc':>22}"
    lines = [header, "-" * len(header)]
    for name, metrics in results.items():
        per_type = "/".join("-" if np.isnan(v) else f"{v:.2f}" for v in metrics.per_type("mAP"))
        lines.append(f"{name:<20}" + "".join(f"{metrics.average(m):>10.3f}" for m in SHOWN)
                     + f"{per_type:>22}")
    return "\n".join(lines)


def demo(model, scenarios: list, out, pictures: int = 4, precision: str = "fp32") -> dict:
    """Predict, score against constant velocity, draw (module docstring)."""
    from mgtr_ref.baselines import constant_velocity
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.training import predict_scenarios
    from mgtr_ref.viz import picture_paths, save_scenario_png, target_extent

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    predictions = predict_scenarios(model, scenarios, precision=precision)
    predictions.save(out / "predictions.npz")
    results = {"MGTR (pretrained)": evaluate_predictions(scenarios, predictions),
               "constant velocity": evaluate_predictions(scenarios,
                                                         constant_velocity(scenarios))}
    chosen = scenarios[:pictures]
    for scenario, picture in zip(chosen, picture_paths(out, chosen), strict=True):
        shown = predictions_by_track(scenario, predictions)
        save_scenario_png(scenario, picture, predictions=shown,
                          extent=target_extent(scenario, shown))
    return results
