"""Bird's-eye-view pictures of a scenario with matplotlib.

``draw_scenario`` shows the map styled by feature type, agents as oriented boxes coloured by
type (the self-driving car in its own colour), each agent's history and, for the tracks to
predict, the ground-truth future; traffic-signal states at the shown step; optionally the LiDAR
sweep coloured by semantic class, and predicted modes with their probabilities;
``scenario_legend`` explains them beside the axes (the LiDAR classes by their point counts).

Taught in notebook 01 (``notebooks/01_scenes.ipynb``).

Deviations from the paper: none (figures only).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.patheffects as path_effects
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon

from mgtr_ref.scenario import (Crosswalk, Driveway, LaneCenter, LaneType, LidarClass,
                               ObjectType, RoadEdge, RoadLine, Scenario, SpeedBump, StopSign)
from mgtr_ref.utils import safe_file_name, save_figure

AGENT_COLORS = {ObjectType.VEHICLE: "#1f77b4", ObjectType.PEDESTRIAN: "#d62728",
                ObjectType.CYCLIST: "#2ca02c", ObjectType.OTHER: "#7f7f7f",
                ObjectType.UNSET: "#7f7f7f"}
SDC_COLOR = "#9467bd"
# Signal state -> colour (stop red, caution amber, go green, unknown grey); arrows alike.
SIGNAL_COLORS = {0: "#9e9e9e", 1: "#e53935", 2: "#ffb300", 3: "#43a047", 4: "#e53935",
                 5: "#ffb300", 6: "#43a047", 7: "#e53935", 8: "#ffb300"}
LIDAR_COLORS = {
    LidarClass.UNDEFINED: "#bdbdbd", LidarClass.CAR: "#1565c0", LidarClass.TRUCK: "#0d47a1",
    LidarClass.BUS: "#283593", LidarClass.OTHER_VEHICLE: "#5c6bc0",
    LidarClass.MOTORCYCLIST: "#00838f", LidarClass.BICYCLIST: "#2e7d32",
    LidarClass.PEDESTRIAN: "#c62828", LidarClass.SIGN: "#f9a825",
    LidarClass.TRAFFIC_LIGHT: "#ff6f00", LidarClass.POLE: "#ab47bc",
    LidarClass.CONSTRUCTION_CONE: "#ff3d00", LidarClass.BICYCLE: "#66bb6a",
    LidarClass.MOTORCYCLE: "#26a69a", LidarClass.BUILDING: "#6d4c41",
    LidarClass.VEGETATION: "#7cb342", LidarClass.TREE_TRUNK: "#3e2723",
    LidarClass.CURB: "#212121", LidarClass.ROAD: "#9e9e9e", LidarClass.LANE_MARKER: "#fafafa",
    LidarClass.OTHER_GROUND: "#c8b89a", LidarClass.WALKABLE: "#4dd0e1",
    LidarClass.SIDEWALK: "#f48fb1"}
# The ground a pedestrian may walk on stands out from the rest: sidewalk pink, other walkable
# ground cyan, other ground tan, buildings brown, poles purple (not the buildings' brown).


def _road_line_style(line_type: int) -> dict:
    """RoadLineType -> line style: yellow for 4-8, dashed for broken, thicker for double."""
    color = "#e0a800" if line_type >= 4 else "#757575"
    dashed = line_type in (1, 4, 5, 8)
    double = line_type in (3, 5, 7, 8)
    return dict(color=color, lw=1.8 if double else 1.0, ls=(0, (4, 3)) if dashed else "-")


def draw_map(ax, scenario: Scenario) -> None:
    """Draw every map feature of the scenario, styled by kind and type."""
    for feature in scenario.map_features:
        if isinstance(feature, LaneCenter):
            bike = feature.lane_type == LaneType.BIKE_LANE
            ax.plot(*feature.polyline[:, :2].T, color="#66bb6a" if bike else "#c8c8c8",
                    lw=0.8, ls=(0, (1, 2)), zorder=1)
        elif isinstance(feature, RoadLine):
            ax.plot(*feature.polyline[:, :2].T, zorder=2, **_road_line_style(feature.line_type))
        elif isinstance(feature, RoadEdge):
            ax.plot(*feature.polyline[:, :2].T, color="#212121", lw=1.6, zorder=2)
        elif isinstance(feature, (Crosswalk, SpeedBump, Driveway)):
            style = {Crosswalk: dict(facecolor="#eeeeee", edgecolor="#9e9e9e", hatch="////"),
                     SpeedBump: dict(facecolor="#ffcc80", edgecolor="#ef6c00"),
                     Driveway: dict(facecolor="#efebe9", edgecolor="#a1887f")}[type(feature)]
            ax.add_patch(Polygon(feature.polygon[:, :2], closed=True, lw=0.8, zorder=1, **style))
        elif isinstance(feature, StopSign):
            ax.plot(*feature.position[:2], marker="8", ms=11, color="#b71c1c", mec="white",
                    mew=1.5, zorder=4)
            ax.annotate("STOP", feature.position[:2], fontsize=4, color="white", ha="center",
                        va="center", zorder=4)


def draw_signals(ax, scenario: Scenario, t: int) -> None:
    """Traffic-signal states of step ``t`` as coloured dots at their stop points."""
    idx = scenario.signals.at(t)  # (S_t,)
    if idx.size == 0:
        return
    colors = [SIGNAL_COLORS.get(int(s), "#9e9e9e") for s in scenario.signals.state[idx]]
    arrows = np.isin(scenario.signals.state[idx], (1, 2, 3))
    pts = scenario.signals.stop_point[idx, :2]  # (S_t, 2)
    for marker, sel in (("o", ~arrows), ("^", arrows)):
        if sel.any():
            ax.scatter(*pts[sel].T, c=np.array(colors)[sel], marker=marker, s=30,
                       edgecolors="black", linewidths=0.5, zorder=6)


def _box_corners(x, y, length, width, heading) -> np.ndarray:
    """(4, 2) corners of an oriented box."""
    c, s = np.cos(heading), np.sin(heading)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]  # (4, 2)
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def draw_agents(ax, scenario: Scenario, t: int) -> None:
    """Oriented boxes at step ``t``, histories up to ``t``; tracks to predict get their future."""
    tracks = scenario.tracks
    predicted = {r.track_index for r in scenario.tracks_to_predict}
    for i in range(len(tracks)):
        color = SDC_COLOR if i == scenario.sdc_track_index else AGENT_COLORS.get(
            int(tracks.object_types[i]), "#7f7f7f")
        past = tracks.valid[i, :t + 1]  # (t+1,)
        if past.any():
            ax.plot(*tracks.states[i, :t + 1][past, :2].T, color=color, lw=1.2, alpha=0.5,
                    zorder=5)
        if i in predicted:
            future = tracks.valid[i, t:]
            ax.plot(*tracks.states[i, t:][future, :2].T, color=color, lw=1.2, ls="--",
                    alpha=0.9, zorder=5)
        if not tracks.valid[i, t]:
            continue
        x, y, _, length, width, _, heading, _, _ = tracks.states[i, t]
        corners = _box_corners(x, y, max(length, 0.5), max(width, 0.5), heading)
        focus = i in predicted or i == scenario.sdc_track_index
        ax.add_patch(Polygon(corners, closed=True, facecolor=color, alpha=0.9 if focus else 0.45,
                             edgecolor="black" if focus else color, lw=1.5 if focus else 0.5,
                             zorder=7))
        nose = corners[:2].mean(axis=0)
        ax.plot([x, nose[0]], [y, nose[1]], color="white", lw=0.8, zorder=8)
        if i in predicted:
            ax.annotate(str(i), (x, y), xytext=(4, 4), textcoords="offset points",
                        fontsize=7, zorder=9)


def lidar_palette() -> np.ndarray:
    """(23,) colour of each ``LidarClass`` (index by class), grey where none is set."""
    return np.array([LIDAR_COLORS.get(int(c), "#bdbdbd") for c in range(len(LidarClass))])


def draw_lidar(ax, scenario: Scenario, max_points: int = 40000) -> None:
    """LiDAR points in the world frame, coloured by class (``scenario_legend`` names them)."""
    sweep = scenario.lidar
    if sweep is None:
        return
    world = sweep.points_world()  # (N, 3)
    step = max(1, len(world) // max_points)
    labels = sweep.labels[::step]
    ax.scatter(world[::step, 0], world[::step, 1], c=lidar_palette()[labels], s=0.6, lw=0,
               zorder=3)


HALO = [path_effects.withStroke(linewidth=2.5, foreground="white")]  # labels over lines


def draw_predictions(ax, predictions: dict) -> None:
    """``predictions``: track index -> (trajectories (K, T, 2) world frame, probabilities (K,))."""
    for trajectories, probs in predictions.values():
        for traj, p in zip(np.asarray(trajectories), np.asarray(probs), strict=True):
            ax.plot(*traj.T, color="#ff8f00", lw=1.0 + 2.0 * p, alpha=0.35 + 0.65 * p, zorder=6)
            ax.plot(*traj[-1], marker="o", ms=3, color="#ff8f00", zorder=6)
            ax.annotate(f"{p:.2f}", traj[-1], fontsize=7.5, xytext=(2, 2),
                        textcoords="offset points", zorder=9, path_effects=HALO)


def scene_extent(scenario: Scenario, t: int, margin: float = 15.0) -> tuple[float, ...]:
    """(xmin, xmax, ymin, ymax): a square around the SDC holding every track to predict."""
    tracks = scenario.tracks
    centre = tracks.states[scenario.sdc_track_index, t, :2]
    keep = [r.track_index for r in scenario.tracks_to_predict] + [scenario.sdc_track_index]
    xy = tracks.states[keep][tracks.valid[keep]][:, :2]  # (n, 2) all valid positions
    half = float(np.clip(np.abs(xy - centre).max() + margin if len(xy) else 50.0, 30.0, 120.0))
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


def target_extent(scenario: Scenario, predictions: dict | None = None,
                  margin: float = 10.0, tracks: list[int] | None = None) -> tuple[float, ...]:
    """(xmin, xmax, ymin, ymax): a square around the tracks to predict (or ``tracks``, track
    indices), their whole valid paths and any predicted trajectories (``draw_predictions``'
    dict), ``margin`` m wider: the zoom at which six modes per agent stay legible."""
    keep = tracks if tracks is not None else (
        [r.track_index for r in scenario.tracks_to_predict] or [scenario.sdc_track_index])
    tracks = scenario.tracks
    parts = [tracks.states[keep][tracks.valid[keep]][:, :2]]
    parts += [np.asarray(t).reshape(-1, 2) for t, _ in (predictions or {}).values()]
    xy = np.concatenate(parts)
    lo, hi = xy.min(0), xy.max(0)
    centre, half = (lo + hi) / 2, float(max((hi - lo).max() / 2 + margin, 20.0))
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


def draw_prediction_panels(scenario: Scenario, predictions: dict, axes, title: str) -> int:
    """Two panels of one scene's predictions (``draw_predictions``' dict): every target's modes
    zoomed to the targets (``axes[0]``, titled ``title``), and the first target alone with its
    true future (``axes[1]``). Returns that target's track index."""
    one = next(iter(predictions))
    draw_scenario(scenario, axes[0], predictions=predictions, legend=False,
                  extent=target_extent(scenario, predictions))
    axes[0].set_title(title)
    alone = {one: predictions[one]}
    draw_scenario(scenario, axes[1], predictions=alone, legend=False,
                  extent=target_extent(scenario, alone, margin=4, tracks=[one]))
    axes[1].set_title(f"agent {one} alone: its 6 modes and its true future (dashed)")
    return one


def draw_scenario(scenario: Scenario, ax=None, *, time_index: int | None = None,
                  lidar: bool = True, predictions: dict | None = None,
                  extent: tuple[float, ...] | None = None, legend: bool = True):
    """Draw a whole scenario at ``time_index`` (default: its current step); returns the axes."""
    t = scenario.current_time_index if time_index is None else time_index
    if ax is None:
        _, ax = plt.subplots(figsize=(8, 8))
    draw_map(ax, scenario)
    if lidar:
        draw_lidar(ax, scenario)
    draw_signals(ax, scenario, t)
    draw_agents(ax, scenario, t)
    if predictions:
        draw_predictions(ax, predictions)
    xmin, xmax, ymin, ymax = extent or scene_extent(scenario, t)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"scenario {scenario.scenario_id}, step {t} (t = {t * 0.1:.1f} s)", fontsize=10)
    if legend:
        scenario_legend(ax, scenario, lidar=lidar, predictions=bool(predictions))
    return ax


def scenario_legend(ax, scenario: Scenario, *, lidar: bool = True, predictions: bool = False,
                    max_lidar_classes: int = 8, beside: bool = True) -> None:
    """Two legends outside ``ax``, to its right, where they cover nothing (or, with ``beside``
    False, inside ``ax``: an empty axes kept for them): what the marks of ``draw_scenario``
    mean (top), and the sweep's LiDAR classes with their point counts, the commonest
    ``max_lidar_classes`` first and the rest summed in one line (bottom)."""
    x = 1.02 if beside else 0.0
    handles = [Patch(color=AGENT_COLORS[k], label=k.name.lower()) for k in
               (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST)]
    handles += [Patch(color=SDC_COLOR, label="self-driving car"),
                Line2D([], [], color="k", ls="--", label="future (to predict)"),
                Line2D([], [], color="k", alpha=0.5, label="history"),
                Line2D([], [], ls="", marker="o", color=SIGNAL_COLORS[4], mec="k",
                       label="signal: stop (\u25b2 arrow)"),
                Line2D([], [], ls="", marker="o", color=SIGNAL_COLORS[6], mec="k",
                       label="signal: go"),
                Line2D([], [], ls="", marker="8", color="#b71c1c", mec="white", ms=8,
                       label="stop sign")]
    if predictions:
        handles.append(Line2D([], [], color="#ff8f00", label="predicted modes"))
    marks = ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(x, 1.0),
                      fontsize=7, title="scene", title_fontsize=8)
    if not lidar or scenario.lidar is None or not len(scenario.lidar.labels):
        return
    labels, counts = np.unique(scenario.lidar.labels, return_counts=True)
    order = np.argsort(-counts, kind="stable")                      # commonest first
    colors = lidar_palette()
    shown = [Line2D([], [], ls="", marker="o", ms=5, color=colors[labels[i]], mec="#616161",
                    mew=0.5, label=f"{LidarClass(labels[i]).name.lower()} ({counts[i]})")
             for i in order[:max_lidar_classes]]
    rest = order[max_lidar_classes:]
    if len(rest):
        shown.append(Line2D([], [], ls="", label=f"{len(rest)} other classes "
                                                  f"({counts[rest].sum()})"))
    ax.add_artist(marks)                     # a second ax.legend would replace the first
    ax.legend(handles=shown, loc="lower left", bbox_to_anchor=(x, 0.0), fontsize=7,
              title="LiDAR class (points)", title_fontsize=8)


def picture_paths(folder, scenarios) -> list[Path]:
    """``folder/<id>.png`` for each scene, its id made a safe file name
    (``mgtr_ref.utils.safe_file_name``: an id read from a file never leads outside ``folder``,
    and two scenes never share a picture)."""
    taken: set[str] = set()
    return [Path(folder) / f"{safe_file_name(s.scenario_id, taken)}.png" for s in scenarios]


def save_scenario_png(scenario: Scenario, path, **kwargs) -> None:
    """Draw ``scenario`` (see ``draw_scenario``) and write it as a PNG file (atomically:
    ``mgtr_ref.utils.save_figure``)."""
    fig, ax = plt.subplots(figsize=(10.5, 8))          # the legends stand to the right
    draw_scenario(scenario, ax, **kwargs)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)
