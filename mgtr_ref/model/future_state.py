"""Future state enhancement (paper Sec. III-B.2, Eq. 4): every agent's future, predicted and fused.

After the encoder, an MLP predicts an ``T = 80``-step future of position and velocity for
every agent from its token,

.. math:: \\mathcal{T}_{scene} = \\mathrm{MLP}(F_e^A) \\in \\mathbb{R}^{N_a \\times T \\times 4},

as offsets from the agent's current position (target frame). The predicted future is encoded
by a polyline encoder (its points: x, y, vx, vy and the time t/T) and fused with the agent
token by an MLP, giving the future-aware agent token the decoder reads. ``future_state_loss``
is the L1 auxiliary loss against the ground truth (Sec. III-D): summed over the valid steps of
each agent, averaged over agents (MTR's normalisation of its dense future loss).

Taught in notebook 07 (``notebooks/07_local_attention_encoder.ipynb``).

Deviations from the paper: the fusion replaces the agent token by MLP([F_A, F_future]), as in
MTR; the paper says "fused" without the form. The loss is the paper's L1 (MTR uses a one-mode
GMM NLL plus L1 on velocity), with MTR's sum over steps.
"""
from __future__ import annotations

import torch
from torch import nn

from mgtr_ref.model.polyline_encoder import PolylineEncoder, mlp


class FutureStateEnhancement(nn.Module):
    """Agent tokens (B, A, C) -> future-aware tokens (B, A, C) and futures (B, A, T, 4)."""

    def __init__(self, d_model: int, steps: int, hidden: int):
        super().__init__()
        self.steps = steps
        self.head = mlp([d_model, hidden, hidden, steps * 4], final_activation=False)
        self.encode = PolylineEncoder(5, hidden, d_model)
        self.fuse = mlp([2 * d_model, hidden, d_model], final_activation=False)

    def forward(self, agent_tokens, agent_positions, agent_mask):
        """agent_tokens (B, A, C), agent_positions (B, A, 3), agent_mask (B, A) bool."""
        b, a, _ = agent_tokens.shape
        future = self.head(agent_tokens).view(b, a, self.steps, 4)          # T_scene, offsets
        future = torch.cat([future[..., :2] + agent_positions[..., None, :2], future[..., 2:]], -1)
        t = torch.linspace(1 / self.steps, 1.0, self.steps, device=future.device)
        points = torch.cat([future, t.expand(b, a, -1)[..., None]], -1)    # (B, A, T, 5)
        step_mask = agent_mask[..., None].expand(-1, -1, self.steps)
        encoded = self.encode(points, step_mask)                            # (B, A, C)
        fused = self.fuse(torch.cat([agent_tokens, encoded], -1))           # (B, A, C)
        return fused * agent_mask[..., None], future


def future_state_loss(future, target, target_mask, agent_mask) -> torch.Tensor:
    """L1 between predicted (B, A, T, 4) and true futures, normalised as MTR's dense loss.

    Summed over the 4 channels and the valid steps of each agent (as ``L_GMM`` and the
    velocity term sum over steps), averaged over the sample's agents with a valid future,
    then over the samples that have one."""
    valid = (target_mask & agent_mask[..., None]).float()                   # (B, A, T)
    per_agent = ((future - target).abs().sum(-1) * valid).sum(-1)           # (B, A)
    has = (valid.sum(-1) > 0).float()                                       # (B, A)
    per_sample = (per_agent * has).sum(1) / has.sum(1).clamp(min=1.0)      # (B,)
    samples = (has.sum(1) > 0).float()
    return (per_sample * samples).sum() / samples.sum().clamp(min=1.0)
