"""Inference (paper Sec. IV-B): K candidates -> 6 trajectories by NMS, in the world frame.

"NMS is applied to post-process predictions, resulting in 6 final trajectories per sample."
From the last decoder layer: probabilities ``softmax(p)`` over the K candidates; greedy
non-maximum suppression on endpoints (pick the most probable remaining candidate, drop every
candidate whose endpoint lies within ``nms_distance`` of it, repeat); if fewer than 6 groups
remain, the most probable suppressed candidates fill the list (as MTR). The 6 probabilities
are renormalised to sum to 1, and the means ``μ`` are moved from the agent's frame back to the
world frame.

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: renormalising the 6 probabilities (MTR does it in its evaluation
script); the threshold (2.5 m, MTR's) is a config field per agent type (UNSET and OTHER
use the vehicle radius, as they use the vehicle goals: ``goal_type_index``).
"""
from __future__ import annotations

import torch

from mgtr_ref.model.decoder import MEAN
from mgtr_ref.model.intention_goals import goal_type_index
from mgtr_ref.model.local_attention import distances


def nms(probs: torch.Tensor, endpoints: torch.Tensor, threshold: torch.Tensor,
        num_modes: int) -> torch.Tensor:
    """Greedy endpoint NMS: probs (B, K), endpoints (B, K, 2), threshold (B,) -> (B, M) indices."""
    b, k = probs.shape
    dist = distances(endpoints, endpoints)                               # (B, K, K)
    alive = torch.ones(b, k, dtype=torch.bool, device=probs.device)
    taken = torch.zeros(b, k, dtype=torch.bool, device=probs.device)
    picks = []
    for _ in range(num_modes):  # M greedy picks
        free = probs.masked_fill(~alive | taken, -1.0)
        fallback = probs.masked_fill(taken, -1.0)                         # suppressed ones
        best = torch.where(free.amax(1) >= 0, free.argmax(1), fallback.argmax(1))  # (B,)
        picks.append(best)
        taken[torch.arange(b), best] = True
        alive &= dist[torch.arange(b), best] > threshold[:, None]
    return torch.stack(picks, 1)


def to_world(xy: torch.Tensor, origin: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """(B, ..., 2) agent-frame points -> world frame, with origin (B, 3) and heading (B,)."""
    heading, origin = heading.double(), origin.double()
    c, s = torch.cos(heading), torch.sin(heading)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # (B, 2, 2)
    shape = xy.shape
    flat = xy.reshape(shape[0], -1, 2).double() @ rot.transpose(1, 2)
    return (flat + origin[:, None, :2]).reshape(shape)


def select_modes(logits, trajectories, target_types, nms_distance, num_modes: int):
    """(B, K), (B, K, T, 7) -> (B, M, T, 2) agent-frame means and (B, M) probabilities."""
    logits, trajectories = logits.float(), trajectories.float()            # fp32 under autocast
    probs = torch.softmax(logits, -1)
    table = torch.tensor(nms_distance, device=logits.device)
    threshold = table[goal_type_index(target_types)]                      # (B,)
    picks = nms(probs, trajectories[:, :, -1, MEAN], threshold, min(num_modes, probs.shape[1]))
    rows = torch.arange(len(picks), device=picks.device)[:, None]
    chosen = probs[rows, picks]
    return trajectories[rows, picks, :, MEAN], chosen / chosen.sum(1, keepdim=True)
