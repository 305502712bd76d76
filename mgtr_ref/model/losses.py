"""Training losses (paper Sec. III-D): L_aux + mean over layers of (L_GMM + L_vel + L_cls).

.. math::
    \\mathcal L = w_{aux}\\mathcal L_{aux} + \\frac1{J}\\sum_{j=1}^{J}\\big(w_{GMM}
        \\mathcal L_{GMM}^j + w_{vel}\\mathcal L_{vel}^j + w_{cls}\\mathcal L_{cls}^j\\big)

over the ``J`` decoder layers (deep supervision), each term averaged over the samples of the
batch whose target has a valid future step.

* ``L_GMM``: negative log-likelihood of the target's true positions under the bivariate
  Gaussian of **one** mode per sample (hard assignment), summed over valid steps:

  .. math::
      -\\log \\mathcal N(y \\mid \\mu, \\Sigma) = \\log 2\\pi + \\log\\sigma_x + \\log\\sigma_y
      + \\tfrac12 \\log(1-\\rho^2) + \\frac{1}{2(1-\\rho^2)}
        \\Big(\\tfrac{d_x^2}{\\sigma_x^2} + \\tfrac{d_y^2}{\\sigma_y^2}
        - \\tfrac{2\\rho d_x d_y}{\\sigma_x\\sigma_y}\\Big)

  with ``log σ`` clipped to [-1.609, 5] (σ from 0.2 m to 148 m) and ``ρ`` to [-0.5, 0.5], as MTR.
* ``L_vel``: L1 of that mode's velocities (MTR; weight 0.5).
* ``L_cls``: cross-entropy of the logits ``p`` with the assigned mode as the class.
* ``L_pos`` (ours, weight ``position_weight``, 0 by default: off): the L1 of that mode's
  positions, summed over valid steps, the positions' counterpart of ``L_vel``. Its gradient
  does not shrink as σ grows, where the NLL's on μ is divided by σ²
  (``benchmarks/fit_town.py --position-weight``).
* ``L_aux``: the L1 future-state loss of all agents, summed over steps like ``L_GMM`` and
  ``L_vel`` (``future_state.future_state_loss``).

The assigned mode: the paper "selects the best matching mode" citing MTR, whose code picks the
**intention goal nearest to the true endpoint** (``assignment="nearest_goal"``, our default: the
query then always learns the same region of the goal set, and the assignment does not chase the
network's own early, random outputs). ``assignment="best_mode"`` picks the mode whose predicted
trajectory has the smallest mean error, per layer. Every layer is supervised (deep supervision),
the layer losses averaged (as MTR; the sum would weigh the decoder 6 times the auxiliary loss).

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: the weights and clipping are MTR's; we keep the ``log 2π`` constant,
so the GMM term is a true NLL (MTR drops it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from mgtr_ref.inputs.agent_polylines import FUTURE_POSITION, FUTURE_VELOCITY
from mgtr_ref.inputs.sample import Batch
from mgtr_ref.model.decoder import LOG_SIGMA, MEAN, RHO, VELOCITY, DecoderOutput
from mgtr_ref.model.encoder import EncoderOutput
from mgtr_ref.model.future_state import future_state_loss

LOG_SIGMA_RANGE = (-1.609, 5.0)
RHO_RANGE = (-0.5, 0.5)


@dataclass(frozen=True)
class LossConfig:
    """Weights and the hard-assignment rule (Sec. III-D)."""

    gmm_weight: float = 1.0
    velocity_weight: float = 0.5     # (MTR)
    cls_weight: float = 1.0
    aux_weight: float = 1.0
    position_weight: float = 0.0     # L1 of the mode's positions, σ-free (ours; 0: off)
    assignment: str = "nearest_goal"  # or "best_mode"

    def __post_init__(self) -> None:
        if self.assignment not in ("nearest_goal", "best_mode"):
            raise ValueError(f"assignment must be 'nearest_goal' or 'best_mode', got "
                             f"{self.assignment!r}")


def gmm_nll(params: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """NLL of a bivariate Gaussian per step, summed over valid steps.

    params (..., T, >=5): μx, μy, log σx, log σy, ρ; target (..., T, 2); mask (..., T) -> (...,)."""
    log_sx, log_sy = params[..., LOG_SIGMA].clamp(*LOG_SIGMA_RANGE).unbind(-1)
    rho = params[..., RHO].clamp(*RHO_RANGE)
    dx, dy = (target - params[..., MEAN]).unbind(-1)
    dx, dy = dx / log_sx.exp(), dy / log_sy.exp()
    one_minus = 1 - rho ** 2
    nll = (math.log(2 * math.pi) + log_sx + log_sy + 0.5 * torch.log(one_minus)
           + 0.5 / one_minus * (dx ** 2 + dy ** 2 - 2 * rho * dx * dy))
    return (nll * mask).sum(-1)


def final_valid_positions(future: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, T, 4), (B, T) -> (B, 2) the last valid true position (0 where none)."""
    t = torch.arange(mask.shape[1], device=mask.device)
    last = torch.where(mask, t, -1).amax(1).clamp(min=0)                  # (B,)
    return future[torch.arange(len(last)), last, FUTURE_POSITION]


def assign_modes(rule: str, goals, trajectory, future, mask) -> torch.Tensor:
    """(B,) index of the mode that learns each sample's future (module docstring)."""
    if rule == "nearest_goal":
        end = final_valid_positions(future, mask)                          # (B, 2)
        return torch.linalg.norm(goals - end[:, None], dim=-1).argmin(1)
    error = torch.linalg.norm(trajectory[..., MEAN] - future[:, None, :, FUTURE_POSITION],
                              dim=-1)                                            # (B, K, T)
    ade = (error * mask[:, None]).sum(-1) / mask.sum(-1, keepdim=True).clamp(min=1)
    return ade.argmin(1)


def mgtr_loss(batch: Batch, enc: EncoderOutput, dec: DecoderOutput, goals: torch.Tensor,
              config: LossConfig) -> dict[str, torch.Tensor]:
    """The weighted total and its parts (module docstring); goals (B, K, 2)."""
    future = batch.agent_future[:, 0]                                      # (B, T, 4) target
    mask = batch.agent_future_mask[:, 0].float()                           # (B, T)
    has_future = (mask.sum(1) > 0).float()                                 # (B,)
    denom = has_future.sum().clamp(min=1)
    parts = {"gmm": 0.0, "velocity": 0.0, "cls": 0.0}
    if config.position_weight:                  # logged only where it is on
        parts["position"] = 0.0
    for logits, trajectory in zip(dec.logits, dec.trajectories, strict=True):  # every layer
        logits, trajectory = logits.float(), trajectory.float()           # fp32 under autocast
        mode = assign_modes(config.assignment, goals, trajectory.detach(), future,
                            mask.bool())                                    # (B,)
        chosen = trajectory[torch.arange(len(mode)), mode]                 # (B, T, 7)
        gmm = gmm_nll(chosen, future[..., FUTURE_POSITION], mask)
        vel = ((chosen[..., VELOCITY] - future[..., FUTURE_VELOCITY]).abs().sum(-1) * mask
               ).sum(-1)
        pos = ((chosen[..., MEAN] - future[..., FUTURE_POSITION]).abs().sum(-1) * mask
               ).sum(-1)
        cls = torch.nn.functional.cross_entropy(logits, mode, reduction="none")
        for name, value in (("gmm", gmm), ("velocity", vel), ("cls", cls), ("position", pos)):
            if name not in parts:
                continue
            parts[name] = parts[name] + (value * has_future).sum() / denom / len(dec.logits)
    aux = future_state_loss(enc.future_states.float(), batch.agent_future, batch.agent_future_mask,
                            batch.agent_token_mask)
    total = (config.gmm_weight * parts["gmm"] + config.velocity_weight * parts["velocity"]
             + config.cls_weight * parts["cls"] + config.aux_weight * aux
             + config.position_weight * parts.get("position", 0.0))
    return {"total": total, "aux": aux, **parts}
