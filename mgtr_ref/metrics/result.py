"""The result of an evaluation: per-type, per-horizon values and the averages papers report.

``MotionMetrics.values[metric]`` is a (3 types, 3 horizons) float32 array in the op's order
(vehicle, pedestrian, cyclist) x (3 s, 5 s, 8 s); -1 marks a type with no objects, as the op
reports it. Papers and the leaderboard report the unweighted mean of the 9 type x horizon values
(spec section 7); ``average`` computes it over the types that have objects, never counting -1.

Taught in notebook 10 (``notebooks/10_metrics.ipynb``).

Deviations from the paper: none.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mgtr_ref.metrics.config import (CHALLENGE, METRICS, OFFICIAL_METRICS, REPORTED_TYPES,
                                     MetricsConfig, breakdown_names)

@dataclass(frozen=True)
class MotionMetrics:
    """Evaluator output: ``values[metric]`` (3 types, 3 horizons), ``num_groups`` (3,) per type."""

    values: dict[str, np.ndarray]
    num_groups: np.ndarray
    config: MetricsConfig = CHALLENGE

    def official_dict(self, soft: bool = True) -> dict[str, dict[str, float]]:
        """``{metric: {"TYPE_VEHICLE_5": value, ...}}`` like the oracle's JSON (+ SoftmAP)."""
        names = breakdown_names(self.config)
        metrics = METRICS if soft else OFFICIAL_METRICS
        return {m: dict(zip(names, self.values[m].reshape(-1).astype(float).tolist(),
                            strict=True))
                for m in metrics}

    def present(self) -> np.ndarray:
        """(3,) bool: the type has at least one prediction group."""
        return np.asarray(self.num_groups) > 0

    def per_type(self, metric: str) -> np.ndarray:
        """(3,) mean over the three horizons per type; NaN for a type with no objects."""
        v = self.values[metric].astype(np.float64)
        return np.where(self.present(), v.mean(1), np.nan)

    def average(self, metric: str, horizon_index: int | None = None) -> float:
        """Mean over types with objects of the 9 (or, for one horizon, 3) values; NaN if none."""
        v = self.values[metric].astype(np.float64)[self.present()]
        if horizon_index is not None:
            v = v[:, horizon_index]
        return float(v.mean()) if v.size else float("nan")

    def table(self) -> str:
        """Paper-style text table: rows per horizon and type, one column per metric."""
        header = f"{'horizon':<8}{'type':<12}" + "".join(f"{m:>12}" for m in METRICS)
        lines = [header, "-" * len(header)]
        horizons = [f"{h} s" for h in self.config.horizons_seconds()]
        for h, label in [*enumerate(horizons), (None, "avg")]:
            for t, name in enumerate(REPORTED_TYPES):
                cells = [self._cell(m, t, h) for m in METRICS]
                lines.append(f"{label:<8}{name.title():<12}" + "".join(cells))
            cells = [f"{self.average(m, h):>12.4f}" for m in METRICS]
            lines.append(f"{label:<8}{'Average':<12}" + "".join(cells))
        counts = ", ".join(f"{n.lower()} {int(c)}"
                           for n, c in zip(REPORTED_TYPES, self.num_groups, strict=True))
        lines.append(f"agents evaluated: {counts}  (averages skip types without agents)")
        return "\n".join(lines)

    def _cell(self, metric: str, type_index: int, horizon_index: int | None) -> str:
        if not self.present()[type_index]:
            return f"{'-':>12}"
        value = (self.per_type(metric)[type_index] if horizon_index is None
                 else self.values[metric][type_index, horizon_index])
        return f"{value:>12.4f}"

