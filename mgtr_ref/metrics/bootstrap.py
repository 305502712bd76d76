"""Confidence intervals over test scenarios: the scenario bootstrap of the official metrics.

A metric such as mAP is pooled over every prediction group of every scenario, so it is not a
mean of per-scenario numbers; its sampling noise is estimated by redrawing the *scenarios* with
replacement and pooling again (``aggregate`` with each group weighted by how often its
scenario was drawn). Two models scored on the same scenarios are compared *paired*: each draw
uses the same scenarios for both, so the interval is that of their difference, which is far
narrower than the two intervals side by side when the models err on the same scenes.

    stats = group_statistics(inputs)                # once per model
    draws = scenario_draws(num_scenarios, 1000, seed=0)
    low, high = interval(lambda w: aggregate(stats_b, w).average("mAP")
                         - aggregate(stats_a, w).average("mAP"), stats_a, draws)

Percentile intervals (2.5 % and 97.5 % of the draws for 95 %). Deviations from the paper:
none (the paper reports no intervals).

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from mgtr_ref.metrics.motion_metrics import GroupStatistics


def scenario_draws(num_scenarios: int, draws: int, seed: int = 0) -> np.ndarray:
    """(draws, num_scenarios) int: how often each scenario is drawn in each bootstrap draw."""
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, num_scenarios, size=(draws, num_scenarios))
    return np.stack([np.bincount(p, minlength=num_scenarios) for p in picks])


def group_weights(stats: GroupStatistics, scenario_counts: np.ndarray) -> np.ndarray:
    """(G,) weights of the groups for one draw: its scenario's count."""
    return scenario_counts[stats.row]


def check_paired(a: GroupStatistics, b: GroupStatistics) -> None:
    """Paired statistics must score the same groups of the same scenarios in the same order."""
    if a.row.shape != b.row.shape or not (a.row == b.row).all() or \
            not (a.type_index == b.type_index).all():
        raise ValueError("paired bootstrap: the two evaluations score different prediction "
                         "groups (not the same scenarios and agents)")


def interval(statistic: Callable[[np.ndarray], float], stats: GroupStatistics,
             draws: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile interval of ``statistic(weights)`` over the draws; ``weights`` (G,) are the
    group weights of ``stats``' groups (shared by every paired model). NaN draws (a type that
    vanished from the draw) are left out."""
    values = np.array([statistic(group_weights(stats, counts)) for counts in draws])
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)
