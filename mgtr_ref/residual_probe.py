"""What a trained model leaves unused: a probe of its remaining error.

``mgtr_ref.diagnostics`` asks whether a model's predictions *change* when a kind of token is
taken away. This module asks the complementary question: is there information in the model's
own inputs that would have made its predictions *better*, and that it did not use?

The quantity probed is the **remaining error** of the mode that learns each sample (the
intention goal nearest the true endpoint, ``mgtr_ref.model.losses.assign_modes``): the
vector from that mode's predicted 8 s endpoint to the true one, in the target's frame,

.. math:: r = y_T - \\mu_{k^*}(T), \\qquad k^* = \\arg\\min_k \\lVert g_k - y_T \\rVert

A trained decoder should leave ``r`` unpredictable from anything it reads: if it could be
predicted, the regression head should have predicted it. So a separate, nonlinear regressor
(scikit-learn's extremely randomised trees) is fitted from feature blocks of the model's
inputs to ``r`` on **training** scenes and scored on **held-out** scenes, per agent type.
Its held-out coefficient of determination,

.. math:: R^2 = 1 - \\sum \\lVert r - \\hat r \\rVert^2 \\big/
          \\sum \\lVert r - \\bar r_{train} \\rVert^2,

is about 0 (or below) where the block holds nothing the model missed, and above 0 by as much
as the block explains. The feature blocks (``BLOCKS``, all in the target's frame):

* ``"history"``: the target's own 11 history steps (position, heading, velocity,
  acceleration), the learning mode's goal and its predicted endpoint;
* ``"lidar"``: the ``NEAREST`` LiDAR tokens of the sample nearest that predicted endpoint,
  each as its offset from the endpoint, its distance and its predicted class (zeros where
  the model reads no LiDAR or a sample has fewer tokens);
* ``"map"``: the same for the sample's map tokens (offset to the nearest point of each
  polyline, distance, granularity).

A block's *added* R² (``history + lidar`` against ``history``) is what that kind of token
could have contributed beyond the target's own motion. It reads the inputs as the model
received them, after the token budgets: a cue that the token selection dropped cannot show.

Taught with ``benchmarks/residual_probe.py``; the book's LiDAR control chapter
(``book/results/lidar-control/README.md``) reports it.

Deviations from the paper: none (the paper reports no such measurements).
"""
from __future__ import annotations

import numpy as np
import torch

from mgtr_ref.inputs.agent_polylines import (ACCELERATION, FUTURE_POSITION, HEADING, POSITION,
                                             VELOCITY)
from mgtr_ref.inputs.sample import Batch, collate, scene_samples
from mgtr_ref.lidar_net.extractor import CLASS_SLICE
from mgtr_ref.model.decoder import MEAN
from mgtr_ref.model.local_attention import distances, smallest
from mgtr_ref.model.losses import assign_modes
from mgtr_ref.model.mgtr import MGTR

BLOCKS = ("history", "lidar", "map")
NEAREST = 4          # tokens of a kind described per sample, nearest the predicted endpoint
TREES = 300          # extremely randomised trees of the probe
MIN_LEAF = 5         # samples per leaf: the probe's smoothing


def _nearest_tokens(xy, ok, label, end) -> torch.Tensor:
    """(B, N, 2) token positions, (B, N) mask, (B, N) a label per token, (B, 2) endpoints ->
    (B, NEAREST * 4): per nearest token its offset from the endpoint, distance and label
    (all zeros where there is no token)."""
    b = xy.shape[0]
    if not xy.shape[1]:
        return xy.new_zeros(b, NEAREST * 4)
    d = distances(end[:, None], xy)[:, 0].masked_fill(~ok, torch.inf)    # (B, N)
    count = min(NEAREST, xy.shape[1])
    dist, index = smallest(d, count)                # (B, n), ties to the lower index as the kNN
    rows = torch.arange(b)[:, None]
    found = torch.isfinite(dist)[..., None]                                # (B, n, 1)
    parts = torch.cat([xy[rows, index] - end[:, None], dist[..., None],
                       label[rows, index][..., None].float()], -1)         # (B, n, 4)
    parts = torch.where(found, parts, torch.zeros_like(parts))
    out = xy.new_zeros(b, NEAREST, 4)
    out[:, :count] = parts
    return out.flatten(1)


@torch.no_grad()
def _batch_rows(model: MGTR, batch: Batch) -> dict[str, np.ndarray]:
    """The probe's rows of one batch: samples with a valid true position at the last step."""
    _, dec = model(batch)
    future, mask = batch.agent_future[:, 0], batch.agent_future_mask[:, 0]  # (B, T, 4), (B, T)
    goals = model.decoder.goals_for(batch.agent_types[:, 0])              # (B, K, 2)
    mode = assign_modes("nearest_goal", goals, None, future, mask)        # (B,)
    rows = torch.arange(len(mode))
    end = dec.trajectories[-1][rows, mode, -1, MEAN]                      # (B, 2)
    history = batch.agent_features[:, 0]                                  # (B, T_h, 30)
    own = torch.cat([history[..., POSITION], history[..., HEADING], history[..., VELOCITY],
                     history[..., ACCELERATION]], -1).flatten(1)          # (B, T_h * 9)
    lidar_ok = batch.lidar_token_mask
    if not model.config.encoder.use_lidar:
        lidar_ok = torch.zeros_like(lidar_ok)
    lidar_class = batch.lidar_features[..., CLASS_SLICE].argmax(-1) + 1  # LidarClass (B, L)
    map_xy = batch.map_positions[..., :2]                                 # (B, M, 2)
    keep = mask[:, -1]                                                    # (B,)
    blocks = {"history": torch.cat([own, goals[rows, mode], end], 1),
              "lidar": _nearest_tokens(batch.lidar_positions[..., :2], lidar_ok, lidar_class,
                                       end),
              "map": _nearest_tokens(map_xy, batch.map_token_mask, batch.map_granularity,
                                     end)}
    out = {name: v[keep].numpy() for name, v in blocks.items()}
    out["remaining"] = (future[:, -1, FUTURE_POSITION] - end)[keep].numpy()  # (B', 2)
    out["type"] = batch.agent_types[:, 0][keep].numpy()
    return out


def probe_rows(model: MGTR, scenarios, batch_size: int = 16) -> dict[str, np.ndarray]:
    """Over every target of ``scenarios`` with a valid last step: ``remaining`` (S, 2), the
    learning mode's remaining 8 s error (m); ``type`` (S,); and each of ``BLOCKS`` (S, F)."""
    model.eval()
    samples = [s for scenario in scenarios for s in scene_samples(scenario, model.config.inputs)]
    parts = [_batch_rows(model, collate(samples[i: i + batch_size], model.config.inputs))
             for i in range(0, len(samples), batch_size)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def held_out_r2(train_x, train_y, test_x, test_y, seed: int = 0) -> dict[str, float]:
    """Fit the probe on (train_x (S, F), train_y (S, 2)), score it on the test rows:
    ``r2`` (module docstring), and the mean length of the remaining error before
    (``error_m``) and after (``probed_error_m``) the probe's correction."""
    from sklearn.ensemble import ExtraTreesRegressor  # imported here: only the probe needs it

    trees = ExtraTreesRegressor(TREES, min_samples_leaf=MIN_LEAF, random_state=seed, n_jobs=1)
    guess = trees.fit(train_x, train_y).predict(test_x)                   # (S', 2)
    spread = ((test_y - train_y.mean(0)) ** 2).sum()
    return {"r2": float(1 - ((test_y - guess) ** 2).sum() / max(spread, 1e-12)),
            "error_m": float(np.linalg.norm(test_y, axis=1).mean()),
            "probed_error_m": float(np.linalg.norm(test_y - guess, axis=1).mean())}


def residual_probe(train: dict, test: dict, combinations=(("history",), ("history", "lidar"),
                                                          ("history", "map")),
                   seed: int = 0) -> dict[int, dict]:
    """``probe_rows`` of training and held-out scenes -> {ObjectType value: {"train": n,
    "test": n, "+".join(blocks): held_out_r2}} for each type present in both."""
    report = {}
    for kind in sorted(set(train["type"].tolist()) & set(test["type"].tolist())):
        a, b = train["type"] == kind, test["type"] == kind
        entry = {"train": int(a.sum()), "test": int(b.sum())}
        for blocks in combinations:
            x_train = np.concatenate([train[name][a] for name in blocks], 1)
            x_test = np.concatenate([test[name][b] for name in blocks], 1)
            entry["+".join(blocks)] = held_out_r2(x_train, train["remaining"][a], x_test,
                                                  test["remaining"][b], seed)
        report[int(kind)] = entry
    return report
