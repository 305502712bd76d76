"""Reading a real Argoverse 2 LiDAR sweep, to run the extractor outside the simulator.

An Argoverse 2 sensor log stores each sweep as ``sensors/lidar/<timestamp_ns>.feather``: one
row per return with ``x, y, z`` (m, in the *ego-vehicle* frame: origin on the ground under the
rear axle, x forward, z up), ``intensity`` (0-255), ``laser_number`` and ``offset_ns``. Its
``calibration/egovehicle_SE3_sensor.feather`` gives each sensor's pose in that frame
(``sensor_name``, ``qw, qx, qy, qz, tx_m, ty_m, tz_m``).

Our extractor expects the sensor frame of the simulated roof LiDAR (origin at the sensor,
x forward, z up) and intensities in [0, 1]: ``read_av2_sweep`` moves the origin to the
``up_lidar`` position (the ego frame's axes are kept: the sensor is mounted level) and divides
intensities by 255. No labels exist for these points.

Taught in notebook 05b (``notebooks/05b_lidar_extractor.ipynb``).

Deviations from the paper: none (Argoverse 2 is not used by the paper; this is a check of the
domain gap, see ``notebooks/05b_lidar_extractor``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _table(path: Path):
    try:
        import pyarrow.feather as feather
    except ImportError as exc:  # pragma: no cover - pyarrow is a dependency
        raise ImportError("reading Argoverse 2 feather files needs pyarrow") from exc
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    return feather.read_table(path)


def sensor_position(log_dir, sensor: str = "up_lidar") -> np.ndarray:
    """(3,) the sensor's position in the ego frame, from the log's calibration."""
    path = Path(log_dir) / "calibration" / "egovehicle_SE3_sensor.feather"
    table = _table(path).to_pydict()
    names = table.get("sensor_name", [])
    if sensor not in names:
        raise KeyError(f"{path}: no sensor {sensor!r} (sensor_name has {sorted(names)})")
    row = names.index(sensor)
    return np.array([table[k][row] for k in ("tx_m", "ty_m", "tz_m")], np.float64)


def read_av2_sweep(path, log_dir=None) -> np.ndarray:
    """(N, 4) float32 x, y, z (sensor frame, m) and intensity (0-1) of one Argoverse 2 sweep.

    ``log_dir`` (default: three folders up from the sweep) holds the calibration."""
    path = Path(path)
    table = _table(path)
    missing = {"x", "y", "z", "intensity"} - set(table.column_names)
    if missing:
        raise KeyError(f"{path}: missing columns {sorted(missing)}")
    xyz = np.stack([table.column(k).to_numpy().astype(np.float64) for k in "xyz"], 1)  # (N, 3)
    origin = sensor_position(Path(log_dir) if log_dir else path.parents[2])           # (3,)
    intensity = table.column("intensity").to_numpy().astype(np.float64) / 255.0       # (N,)
    return np.concatenate([xyz - origin, intensity[:, None]], 1).astype(np.float32)
