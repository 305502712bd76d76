"""From a scenario to model-ready, padded batches (paper Sec. III-A, all of it).

``scene_samples(scenario, config)`` builds one ``AgentSample`` per agent to predict: its agent
polylines, the map polylines and LiDAR voxels its context search selects, all in its own
frame, plus the ground-truth futures. ``collate(samples)`` pads a list of samples into a
``Batch`` of tensors with masks. ``mgtr_ref.inputs.sample_cache`` stores samples on disk, so
that training does not redo the preprocessing.

Shape letters: ``B`` samples, ``A`` agents, ``T_h`` history steps, ``T`` future steps, ``M``
map tokens (``Ñ_m``), ``N_s`` points per map polyline, ``L`` LiDAR tokens (``Ñ_l``).

Deviations from the paper: none beyond those of the modules it calls.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from mgtr_ref.inputs.agent_polylines import agent_polylines, target_frame
from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.context_search import nearest_tokens, search_centre
from mgtr_ref.inputs.lidar_voxels import empty_voxels, lidar_voxels
from mgtr_ref.inputs.map_polylines import map_polylines
from mgtr_ref.scenario import STATE_HEADING, STATE_VELOCITY, STATE_XY, Scenario


@dataclass
class AgentSample:
    """The model inputs of one agent of interest (NumPy; shapes in the module docstring)."""

    agent_features: np.ndarray     # (A, T_h, C_a) float32, index 0 is the target
    agent_mask: np.ndarray         # (A, T_h) bool
    agent_positions: np.ndarray    # (A, 3) float32
    agent_types: np.ndarray        # (A,) int64
    agent_future: np.ndarray       # (A, T, 4) float32 x, y, vx, vy
    agent_future_mask: np.ndarray  # (A, T) bool
    map_points: np.ndarray         # (M, N_s, C_m) float32
    map_point_mask: np.ndarray     # (M, N_s) bool
    map_granularity: np.ndarray    # (M,) int64
    map_positions: np.ndarray      # (M, 3) float32
    lidar_features: np.ndarray     # (L, 57) float32
    lidar_granularity: np.ndarray  # (L,) int64
    lidar_positions: np.ndarray    # (L, 3) float32
    origin: np.ndarray             # (3,) float64 target frame origin (world)
    heading: np.ndarray            # () float64 target frame heading (world)
    track_id: np.ndarray           # () int64 WOMD track id of the target
    track_index: np.ndarray        # () int64 its index in Scenario.tracks
    scenario_id: str = ""


def _select(scenario, target, maps, voxels, config: InputConfig) -> dict:
    """Context search of one target (Sec. III-A.3): selected map and LiDAR inputs in its frame."""
    frame = target_frame(scenario, target)
    state = scenario.tracks.states[target, scenario.current_time_index]
    where = (state[STATE_XY], float(state[STATE_HEADING]), state[STATE_VELOCITY], config)
    m = nearest_tokens(maps.positions[:, :2], search_centre(*where, "map"), config.num_map_tokens)
    ell = nearest_tokens(voxels.positions[:, :2], search_centre(*where, "lidar"),
                         config.num_lidar_tokens)
    return dict(map_points=maps.in_frame(frame, m), map_point_mask=maps.point_mask[m],
                map_granularity=maps.granularity[m], map_positions=frame.points(maps.positions[m]),
                lidar_features=voxels.in_frame(frame, ell),
                lidar_granularity=voxels.granularity[ell],
                lidar_positions=frame.points(voxels.positions[ell]),
                origin=frame.origin, heading=np.array(frame.heading))


def scene_samples(scenario: Scenario, config: InputConfig,
                  shared: dict | None = None) -> list[AgentSample]:
    """One ``AgentSample`` per entry of ``scenario.tracks_to_predict``.

    ``shared``: a dict passed to every call for one scenario under several configs (the Table
    III rows): the map polylines, LiDAR voxels and agent polylines of equal settings are then
    computed once (``_shared``). A config without LiDAR tokens never runs the extractor."""
    shared = {} if shared is None else shared
    maps = _shared(shared, ("map", config.map_point_spacing, config.map_polyline_points),
                   map_polylines, scenario, config)           # once per scene, world frame
    use_lidar = scenario.lidar is not None and config.num_lidar_tokens > 0
    voxels = (_shared(shared, ("lidar", config.voxel_size, config.lidar_pool_factors,
                               config.lidar_range), lidar_voxels, scenario.lidar, config)
              if use_lidar else empty_voxels())
    samples = []
    for required in scenario.tracks_to_predict:  # at most 8 per WOMD scene
        t = required.track_index
        agents = _shared(shared, ("agents", t, config.history_steps, config.max_agents),
                         agent_polylines, scenario, t, config)
        samples.append(AgentSample(
            agent_features=agents.features, agent_mask=agents.mask,
            agent_positions=agents.positions, agent_types=agents.object_types,
            agent_future=agents.future, agent_future_mask=agents.future_mask,
            track_id=np.array(int(scenario.tracks.ids[t]), np.int64),
            track_index=np.array(t, np.int64),
            scenario_id=scenario.scenario_id, **_select(scenario, t, maps, voxels, config)))
    return samples


def _shared(memo: dict, key: tuple, compute, *args):
    """``memo[key]``, set to ``compute(*args)`` first if missing: the key holds every config
    field the value depends on, so configs that agree on them share it."""
    if key not in memo:
        memo[key] = compute(*args)
    return memo[key]


@dataclass
class Batch:
    """Padded tensors of ``B`` samples (each field as in ``AgentSample``, with a leading B).

    Masks: ``agent_token_mask (B, A)``, ``map_token_mask (B, M)``, ``lidar_token_mask (B, L)``
    mark real tokens; padded tokens are all zeros.
    """

    agent_features: torch.Tensor
    agent_mask: torch.Tensor
    agent_positions: torch.Tensor
    agent_types: torch.Tensor
    agent_future: torch.Tensor
    agent_future_mask: torch.Tensor
    agent_token_mask: torch.Tensor
    map_points: torch.Tensor
    map_point_mask: torch.Tensor
    map_granularity: torch.Tensor
    map_positions: torch.Tensor
    map_token_mask: torch.Tensor
    lidar_features: torch.Tensor
    lidar_granularity: torch.Tensor
    lidar_positions: torch.Tensor
    lidar_token_mask: torch.Tensor
    origin: torch.Tensor
    heading: torch.Tensor
    track_id: torch.Tensor
    track_index: torch.Tensor
    scenario_id: list[str]

    def to(self, device, non_blocking: bool = False) -> "Batch":
        """The same batch on ``device``."""
        return self._map(lambda t: t.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> "Batch":
        """The batch in page-locked memory (``DataLoader(pin_memory=True)`` calls this)."""
        return self._map(torch.Tensor.pin_memory)

    def _map(self, fn) -> "Batch":
        return Batch(**{f.name: fn(getattr(self, f.name))
                        if isinstance(getattr(self, f.name), torch.Tensor)
                        else getattr(self, f.name) for f in fields(self)})


def _pad(arrays: list[np.ndarray], length: int | None = None) -> np.ndarray:
    """Stack arrays along a new axis 0, zero-padding their first axis to a common length."""
    length = max(len(a) for a in arrays) if length is None else length
    out = np.zeros((len(arrays), length) + arrays[0].shape[1:], arrays[0].dtype)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a[:length]
    return out


# How ``collate`` stacks each field of ``AgentSample``: per-sample scalars are stacked; the
# others are padded along their first axis, which counts the tokens of one kind. Agents pad to
# the batch's largest count; map and LiDAR tokens to Ñ_m and Ñ_l when a config is given, and
# then agents to a multiple of AGENT_STEP, so that the encoder's token count N takes few
# values and its matrix shapes repeat from batch to batch (``mgtr_ref.model.shapes``).
AGENT_STEP = 8
SCALAR_FIELDS = ("origin", "heading", "track_id", "track_index")
TOKEN_KIND = {"agent_features": "agent", "agent_mask": "agent", "agent_positions": "agent",
              "agent_types": "agent", "agent_future": "agent", "agent_future_mask": "agent",
              "map_points": "map", "map_point_mask": "map", "map_granularity": "map",
              "map_positions": "map", "lidar_features": "lidar", "lidar_granularity": "lidar",
              "lidar_positions": "lidar"}


def collate(samples: list[AgentSample], config: InputConfig | None = None) -> Batch:
    """Pad and stack samples (map and LiDAR to ``Ñ_m`` and ``Ñ_l``, agents to a multiple of
    ``AGENT_STEP``, when a config is given)."""
    if not samples:
        raise ValueError("collate: no samples (a scenario without tracks_to_predict gives none)")
    get = lambda name: [getattr(s, name) for s in samples]   # noqa: E731
    t = lambda x: torch.from_numpy(np.ascontiguousarray(x))  # noqa: E731
    counts = {"agent": [len(s.agent_types) for s in samples],
              "map": [len(s.map_granularity) for s in samples],
              "lidar": [len(s.lidar_granularity) for s in samples]}
    sizes = {kind: max(max(n), 1) for kind, n in counts.items()}
    if config is not None:  # fixed token counts, and agents in steps: shapes repeat
        sizes.update(map=config.num_map_tokens, lidar=config.num_lidar_tokens,
                     agent=-(-sizes["agent"] // AGENT_STEP) * AGENT_STEP)
    out = {name: t(np.stack(get(name))) for name in SCALAR_FIELDS}
    out.update({name: t(_pad(get(name), sizes[kind])) for name, kind in TOKEN_KIND.items()})
    for kind, n in counts.items():                                       # (B, X) real tokens
        out[f"{kind}_token_mask"] = torch.arange(sizes[kind])[None] < torch.tensor(n)[:, None]
    return Batch(scenario_id=get("scenario_id"), **out)
