"""The whole MGTR model (paper Fig. 2): inputs -> encoder -> decoder -> 6 trajectories.

``MGTRConfig`` gathers every component's frozen config; ``paper()``, ``laptop()`` and
``tiny()`` are its presets (``paper`` holds the paper's stated hyperparameters: 6 + 6 layers,
Ñ_m = 768, Ñ_l = 256, k = 32, 64 goals, batch 10, AdamW 1e-4, 30 epochs, learning rate halved
every two epochs after epoch 20: at epochs 22, 24, 26, 28 as MTR reads it).
``ablation(config, row)`` gives the four rows of Table III.
``MGTR.forward`` returns the encoder's and decoder's outputs; ``loss`` the training loss;
``predict`` the project's ``Predictions`` in the world frame.

Taught in notebook 00 (``notebooks/00_overview.ipynb``), the whole model on one scene, and in
notebook 08 (``notebooks/08_intention_goals_decoder.ipynb``).

Deviations from the paper: see the components' docstrings and ``book/deviations.md``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch
from torch import nn

from mgtr_ref.inputs import config as input_presets
from mgtr_ref.inputs.agent_polylines import VELOCITY
from mgtr_ref.inputs.config import InputConfig
from mgtr_ref.inputs.sample import Batch
from mgtr_ref.model import config as encoder_presets
from mgtr_ref.model.config import EncoderConfig
from mgtr_ref.model.decoder import DecoderConfig, MGTRDecoder
from mgtr_ref.model.encoder import MGTREncoder
from mgtr_ref.model.inference import select_modes, to_world
from mgtr_ref.model.losses import LossConfig, mgtr_loss
from mgtr_ref.predictions import Predictions


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation (Sec. IV-B)."""

    batch_size: int = 10             # per GPU (Sec. IV-B)
    learning_rate: float = 1e-4      # AdamW (Sec. IV-B)
    weight_decay: float = 0.01       # (AdamW default; not given)
    epochs: int = 30                 # (Sec. IV-B)
    decay_start_epoch: int = 20      # halve every 2 epochs after 20: at 22, 24, ... (Sec. IV-B)
    decay_every: int = 2
    decay_factor: float = 0.5
    grad_clip: float = 10.0          # max gradient norm (ours; MTR clips too)
    seed: int = 0


# Fields added to the configs after checkpoints had been written, with the value that gives the
# behaviour those checkpoints were trained with (their defaults may differ since).
BEFORE_FIELD = {"inputs": {"lidar_fixed_offset": (30.0, 0.0)}, "decoder": {"anchor": "line"},
                "loss": {"position_weight": 0.0}}


@dataclass(frozen=True)
class MGTRConfig:
    """Every number of the model and its training, by component."""

    inputs: InputConfig = field(default_factory=InputConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "MGTRConfig":
        """The config of ``to_dict``; a field a stored dict lacks takes its ``BEFORE_FIELD``
        value, the behaviour the model was trained with before the field existed."""
        def build(kind, part):
            values = {**BEFORE_FIELD.get(part, {}), **d[part]}
            return kind(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
        return cls(inputs=build(InputConfig, "inputs"), encoder=build(EncoderConfig, "encoder"),
                   decoder=build(DecoderConfig, "decoder"), loss=build(LossConfig, "loss"),
                   train=build(TrainConfig, "train"))


def paper() -> MGTRConfig:
    return MGTRConfig()


def laptop() -> MGTRConfig:
    return MGTRConfig(inputs=input_presets.laptop(), encoder=encoder_presets.laptop(),
                      decoder=DecoderConfig(num_goals=32, num_layers=4, num_heads=4,
                                            ffn_dim=256, num_motion_map_tokens=96,
                                            num_trajectory_map_tokens=48,
                                            num_motion_lidar_tokens=48,
                                            num_trajectory_lidar_tokens=24),
                      train=TrainConfig(batch_size=16, learning_rate=5e-4, epochs=20,
                                        decay_start_epoch=12))


def small() -> MGTRConfig:
    """The model of the Table III protocols (``mgtr_ref.ablation``): ``laptop`` at half the
    width and fewer tokens and layers, trained for a few epochs at a higher learning rate."""
    return MGTRConfig(inputs=input_presets.small(), encoder=encoder_presets.small(),
                      decoder=DecoderConfig(num_goals=16, num_layers=3, num_heads=4,
                                            ffn_dim=128, dropout=0.0,
                                            num_motion_map_tokens=48,
                                            num_trajectory_map_tokens=24,
                                            num_motion_lidar_tokens=24,
                                            num_trajectory_lidar_tokens=12),
                      train=TrainConfig(batch_size=16, learning_rate=1e-3, epochs=8,
                                        decay_start_epoch=4, decay_every=1))


def tiny() -> MGTRConfig:
    """Width 32, 2 + 2 layers, 8 goals: the preset of the tests and of fitting a few scenes.
    It trains full-batch (64 samples a step: every target of the sample town's 16 scenes or of
    the 3 hand-made ones at once) for 1,500 steps: with batches of 4 for 150 epochs it fitted
    15 of the town's 35 targets within 1 m at 8 s, full-batch for 1,000 epochs 32, for 1,500
    epochs 33 (``benchmarks/fit_town.py``)."""
    return MGTRConfig(inputs=input_presets.tiny(), encoder=encoder_presets.tiny(),
                      decoder=DecoderConfig(num_goals=8, num_layers=2, num_heads=4, ffn_dim=64,
                                            dropout=0.0, num_motion_map_tokens=24,
                                            num_trajectory_map_tokens=12,
                                            num_motion_lidar_tokens=12,
                                            num_trajectory_lidar_tokens=6),
                      train=TrainConfig(batch_size=64, learning_rate=3e-3, epochs=1500,
                                        decay_start_epoch=1200, decay_every=75))


PRESETS = {"paper": paper, "laptop": laptop, "small": small, "tiny": tiny}
ABLATION_ROWS = ("baseline", "multi_granular_map", "multi_granular_lidar", "motion_aware_search")


def ablation(config: MGTRConfig, row: str) -> MGTRConfig:
    """Table III, cumulatively: baseline (coarse map only, no LiDAR, fixed-offset search) ->
    + multi-granular map -> + multi-granular LiDAR -> + motion-aware context search."""
    if row not in ABLATION_ROWS:
        raise ValueError(f"ablation row must be one of {ABLATION_ROWS}, got {row!r}")
    level = ABLATION_ROWS.index(row)
    inputs = replace(config.inputs,
                     map_polyline_points=config.inputs.map_polyline_points if level >= 1
                     else (max(config.inputs.map_polyline_points),),
                     num_lidar_tokens=config.inputs.num_lidar_tokens if level >= 2 else 0,
                     context_search="motion_aware" if level >= 3 else "fixed_offset")
    return replace(config, inputs=inputs, encoder=replace(config.encoder, use_lidar=level >= 2))


class MGTR(nn.Module):
    """Encoder (Sec. III-A, III-B) and decoder (Sec. III-C) with its intention goals."""

    def __init__(self, config: MGTRConfig, goals: np.ndarray | torch.Tensor):
        super().__init__()
        self.config = config
        goals = torch.as_tensor(np.asarray(goals), dtype=torch.float32)
        inputs = config.inputs
        fixed = (dict(map=inputs.fixed_offset, lidar=inputs.lidar_fixed_offset)
                 if inputs.context_search == "fixed_offset" else None)
        self.encoder = MGTREncoder(config.inputs, config.encoder)
        self.decoder = MGTRDecoder(config.encoder.d_model, config.decoder, goals,
                                   config.inputs.search_horizon, fixed)

    def forward(self, batch: Batch):
        enc = self.encoder(batch)
        velocity = batch.agent_features[:, 0, -1, VELOCITY]                # target's, own frame
        dec = self.decoder(enc, batch.agent_types[:, 0], velocity)
        return enc, dec

    def loss(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The training loss; under autocast the forward runs in bf16, the loss in fp32."""
        enc, dec = self(batch)
        goals = self.decoder.goals_for(batch.agent_types[:, 0])
        with torch.autocast(device_type=batch.agent_features.device.type, enabled=False):
            return mgtr_loss(batch, enc, dec, goals, self.config.loss)

    @torch.no_grad()
    def predict(self, batch: Batch) -> Predictions:
        """6 trajectories (80 steps, world frame) and probabilities per sample of the batch."""
        _, dec = self(batch)
        cfg = self.config.decoder
        xy, probs = select_modes(dec.logits[-1], dec.trajectories[-1], batch.agent_types[:, 0],
                                 cfg.nms_distance, cfg.num_modes)
        world = to_world(xy, batch.origin, batch.heading)                  # (B, M, T, 2)
        return Predictions(np.array(batch.scenario_id), batch.track_id.cpu().numpy(),
                           world.float().cpu().numpy(), probs.float().cpu().numpy(),
                           track_index=batch.track_index.cpu().numpy())
