# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 9. GMM heads, the losses, hard assignment and NMS, and a first training run
#
# **Motivation.** The future is multimodal: at a junction a car may go straight, left or
# right. MGTR predicts $K$ candidate trajectories, each a sequence of 2-D Gaussians with a
# probability, learns them with a loss that trains *one* candidate per example, and keeps 6
# distinct candidates at the end.
#
# **The paper (Sec. III-C.3, III-D, IV-B).** Per decoder layer, $p = \mathrm{MLP}(F_d^j) \in
# \mathbb{R}^K$ and $\mathcal{T}_{target} = \mathrm{MLP}(F_d^j) \in \mathbb{R}^{K \times T \times
# 7}$ (GMM parameters and velocity). The loss is $\mathcal{L}_{aux} + \mathcal{L}_{cls} +
# \mathcal{L}_{GMM}$ with "a hard-assignment strategy that selects the best matching mode".
# NMS leaves 6 trajectories.
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 25, 26, 27, 28 and 41 of the [deviations table](../book/deviations.md) are the
# choices its code makes where the paper is silent or differs.

# %%
import inspect
import tempfile

import matplotlib.pyplot as plt
import numpy as np
import torch

from mgtr_ref.course import HANDMADE, setup

rng = setup()

# %% [markdown]
# ## The bivariate Gaussian and its negative log-likelihood
# Each step of each mode is $\mathcal N(\mu, \Sigma)$ with
# $\Sigma = \begin{pmatrix}\sigma_x^2 & \rho\sigma_x\sigma_y\\ \rho\sigma_x\sigma_y &
# \sigma_y^2\end{pmatrix}$; the head outputs $\mu_x, \mu_y, \log\sigma_x, \log\sigma_y, \rho$.

# %%
from mgtr_ref.model.losses import gmm_nll

print(inspect.getsource(gmm_nll))

# %% [markdown]
# **Check against `torch.distributions`.**

# %%
params = torch.tensor([[[1.0, 2.0, np.log(0.5), np.log(2.0), 0.3]]])
target = torch.tensor([[[1.5, 1.0]]])
ours = gmm_nll(params, target, torch.ones(1, 1))
sx, sy, r = 0.5, 2.0, 0.3
cov = torch.tensor([[sx * sx, r * sx * sy], [r * sx * sy, sy * sy]])
ref = -torch.distributions.MultivariateNormal(torch.tensor([1.0, 2.0]), cov).log_prob(
    torch.tensor([1.5, 1.0]))
print(f"ours {ours.item():.5f}   torch.distributions {ref.item():.5f}")

# %%
xs, ys = np.meshgrid(np.linspace(-2, 4, 121), np.linspace(-4, 8, 121))
grid = torch.tensor(np.stack([xs, ys], -1), dtype=torch.float32)
nll = gmm_nll(params.expand(121, 121, 5)[..., None, :], grid[..., None, :],
              torch.ones(121, 121, 1)).numpy()
fig, ax = plt.subplots(figsize=(5, 5))
cs = ax.contourf(xs, ys, np.exp(-nll), levels=12, cmap="Blues")
ax.plot(1.5, 1.0, "r*", ms=12, label="true position")
ax.plot(1.0, 2.0, "k+", ms=12, label="mean μ")
ax.set_aspect("equal")
ax.legend()
ax.set_title("density of one step (σx = 0.5, σy = 2, ρ = 0.3)")
plt.show()

# %% [markdown]
# ## Hard assignment: which mode learns this example?
# Only one of the $K$ modes gets the GMM and velocity losses and is the class of the
# cross-entropy. Our default follows MTR's code: the mode whose **intention goal** is nearest
# to the true endpoint; `LossConfig(assignment="best_mode")` picks the mode whose prediction is
# closest instead.

# %%
from mgtr_ref.model.losses import assign_modes

print(inspect.getsource(assign_modes))

# %% [markdown]
# ## The whole loss, term by term
# For one sample (a target agent with true future $y_t$, valid steps $m_t \in \{0, 1\}$,
# $t = 1 \dots T$) and one decoder layer $j$, let $k^*$ be its assigned mode and
# $\mu_t, \sigma_{x,t}, \sigma_{y,t}, \rho_t, \hat v_t$ that mode's outputs at step $t$, with
# $d_t = y_t - \mu_t$:
#
# $$ \mathcal L_{GMM}^j = \sum_t m_t \Big[\log 2\pi + \log\sigma_{x,t} + \log\sigma_{y,t}
#    + \tfrac12\log(1-\rho_t^2) + \frac{1}{2(1-\rho_t^2)}\Big(\frac{d_{x,t}^2}{\sigma_{x,t}^2}
#    + \frac{d_{y,t}^2}{\sigma_{y,t}^2} - \frac{2\rho_t d_{x,t} d_{y,t}}{\sigma_{x,t}
#    \sigma_{y,t}}\Big)\Big] $$
#
# (with $\log\sigma$ clipped to $[-1.609, 5]$ and $\rho$ to $[-0.5, 0.5]$, as MTR),
#
# $$ \mathcal L_{vel}^j = \sum_t m_t \,\lVert \hat v_t - v_t \rVert_1, \qquad
#    \mathcal L_{cls}^j = -\log \frac{e^{p_{k^*}}}{\sum_k e^{p_k}} $$
#
# (the velocity term is MTR's; the classifier's target is the assigned mode). The
# future-state head of notebook 7 adds, over the sample's agents $a$ with a valid future
# ($A'$ of them), the L1 of every predicted state $\hat s_{a,t} = (x, y, v_x, v_y)$:
#
# $$ \mathcal L_{aux} = \frac{1}{A'} \sum_a \sum_t m_{a,t} \lVert \hat s_{a,t} - s_{a,t}
#    \rVert_1 . $$
#
# **Deep supervision**: every one of the $J$ decoder layers predicts and is trained, and the
# layer losses are averaged; each term is averaged over the batch's samples that have a valid
# future:
#
# $$ \mathcal L = w_{aux}\mathcal L_{aux} + \frac1J \sum_{j=1}^{J}\big(w_{GMM}\mathcal
#    L_{GMM}^j + w_{vel}\mathcal L_{vel}^j + w_{cls}\mathcal L_{cls}^j\big), \qquad
#    w_{GMM} = w_{cls} = w_{aux} = 1,\ w_{vel} = 0.5 . $$
#
# `mgtr_loss` is exactly this; its parts come back by name (`total`, `gmm`, `velocity`,
# `cls`, `aux`), which is what the training log prints.

# %% [markdown]
# ## NMS: 6 distinct trajectories out of K
# Greedy: take the most probable candidate, drop all candidates whose endpoints are within
# 2.5 m of it, repeat six times.

# %%
from mgtr_ref.model.inference import nms

print(inspect.getsource(nms))
ends = torch.tensor(np.concatenate([rng.normal([30, 0], 1.5, (20, 2)),
                                    rng.normal([20, 15], 1.5, (14, 2)),
                                    rng.normal([22, -12], 3.0, (30, 2))]), dtype=torch.float32)
probs = torch.softmax(torch.tensor(rng.normal(0, 1, 64), dtype=torch.float32), 0)
picks = nms(probs[None], ends[None], torch.tensor([2.5]), 6)[0]
fig, ax = plt.subplots(figsize=(6, 5))
ax.scatter(*ends.T, s=2000 * probs, c="0.6", label="64 candidate endpoints (area = p)")
for rank, i in enumerate(picks.tolist()):
    ax.add_patch(plt.Circle(ends[i].tolist(), 2.5, fill=False, color="#d81b60"))
    ax.annotate(str(rank + 1), ends[i].tolist(), color="#d81b60", fontsize=11)
ax.set_aspect("equal")
ax.legend(loc="lower left", fontsize=8)
ax.set_title("NMS: the 6 picks (numbered) and their 2.5 m suppression radius")
plt.show()
print("picked candidates:", picks.tolist())

# %% [markdown]
# ## A first training run
# The `tiny` preset trained full-batch on the three included scenes, 12 agents to predict,
# for 400 steps here (its default is 1,500: `tests/test_overfit.py` trains those).
# A falling loss says little on its own (an earlier version of this model cut its loss 200x
# while 6 of these 12 agents ended 27-34 m from their true endpoint), so we score the fit
# with the Waymo metrics of notebook 10, on the same 12 agents.

# %% tags=["nbval-ignore-output"]
from mgtr_ref.model.mgtr import tiny
from mgtr_ref.training import predict_scenarios, read_all, train

data = [HANDMADE]
with tempfile.TemporaryDirectory() as run:
    model = train(tiny(), data, run, epochs=400, progress=False)
losses = [h["loss"] for h in model.history]
print(f"{len(losses)} epochs; training loss {losses[0]:.0f} -> {losses[-1]:.0f}")
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.semilogy(np.arange(1, len(losses) + 1), losses)
ax.set_xlabel("epoch")
ax.set_ylabel("training loss")
ax.set_title("tiny preset on the 12 agents of the sample scenes")
plt.show()

# %% tags=["nbval-ignore-output"]
from mgtr_ref.metrics.evaluate import evaluate_predictions
from mgtr_ref.scenario import ObjectType

scenes = read_all(data)
pred = predict_scenarios(model, scenes)
result = evaluate_predictions(scenes, pred)
print(result.table())

# %% [markdown]
# **Check, per agent:** the distance from the true 8 s position to the nearest of the 6
# predicted endpoints (minFDE at 8 s), and the path length.

# %% tags=["nbval-ignore-output"]
by_id = {s.scenario_id: s for s in scenes}
fde = []
for r in range(len(pred)):
    s = by_id[str(pred.scenario_id[r])]
    t, now = int(pred.track_index[r]), s.current_time_index
    truth = s.tracks.states[t, now + 80, :2]
    fde.append(np.linalg.norm(pred.trajectory[r][:, -1] - truth, axis=-1).min())
    length = np.linalg.norm(truth - s.tracks.states[t, now, :2])
    kind = ObjectType(int(s.tracks.object_types[t])).name.lower()
    print(f"{s.scenario_id}  track {t:2d}  {kind:>10}"
          f"  path {length:4.1f} m  minFDE {fde[-1]:.2f} m")
print(f"within 1 m: {np.mean(np.array(fde) <= 1.0):.0%} of the agents")

# %% [markdown]
# At 8 s every agent, or nearly every (the count is printed above), ends within a metre of the
# truth, the 40 m left turns and the cyclists included: the model can fit what it sees
# (`tests/test_overfit.py` asserts at least 90 % of the agents, and every path longer than
# 30 m). The table shows what is fitted least: the rows furthest from zero, and rows whose mAP
# is below 1, where a mode near the truth exists but is outranked (with a miss, none was
# near): the ranking is learned after the regression (notebook 8).
# Which agents and rows are left short after 400 steps changes with the last digits of the
# arithmetic: a kernel that sums in another order trains another fit of the same quality.
# None of this says anything about new scenes.
#
# In the picture, the modes that no example trained (probability 0.00) wander: only the
# mode assigned to an example gets a regression loss (hard assignment), the others are
# shaped only by the weights they share.

# %% [markdown]
# **Which term drives the training?** `mgtr_ref.diagnostics.loss_shares` weighs each term of
# the loss above on a batch and gives its share of the sum of their magnitudes (the GMM term
# is a true negative log-likelihood, so it turns negative once σ shrinks below about
# 0.4 m). Here on the trained model and its 12 agents, and at its first step (the same
# weights' initialisation, seeded):

# %% tags=["nbval-ignore-output"]
from mgtr_ref.diagnostics import loss_shares
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.model.mgtr import MGTR
from mgtr_ref.utils import seed_everything

batch = collate([x for s in scenes for x in scene_samples(s, model.config.inputs)],
                model.config.inputs)
seed_everything(model.config.train.seed)           # as train() seeds before building it
fresh = MGTR(model.config, model.decoder.goals)
for name, shares in (("first step", loss_shares(fresh, batch)),
                     ("after training", loss_shares(model, batch))):
    print(f"{name:15}" + "   ".join(f"{term} {v['weighted']:8.1f} ({v['share']:4.0%})"
                                    for term, v in shares.items()))

# %% [markdown]
# The auxiliary L1 of the future-state head, in metres and m/s summed over 80 steps and four
# channels, outweighs the other terms at the first step and still after training, when the
# target's own terms have been driven down (the GMM term below zero, as σ shrank); MTR's dense
# future loss is a likelihood of a few units a step instead. The deviations table (row 26)
# says what changing its weight did.

# %%
from mgtr_ref.demo import predictions_by_track
from mgtr_ref.viz import draw_prediction_panels

scene = scenes[0]
shown = predictions_by_track(scene, pred)                 # track index -> (modes, scores)
fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
draw_prediction_panels(scene, shown, axes,
                       "6 predicted trajectories per agent (orange) after the short training")
fig.tight_layout()
plt.show()

# %% [markdown]
# How to read it: each mode is drawn with a width and opacity that grow with its probability,
# which the label at its endpoint gives. Each target has one bold, smooth mode near its true
# future, and faint modes that wander from step to step. The faint ones are modes that no
# training example was assigned to. Hard assignment fits the means of one mode per example,
# the one whose goal lies nearest the true endpoint. With 12 targets and 8 goals per type,
# most modes of a target are never fitted: their 80 per-step offsets come from the shared
# regression head applied to query content it was never fitted on, and only the
# classification loss, which pushes their probability towards 0, is about them.

# %% [markdown]
# ## Implement it
# Now write the loss's Gaussian term, its assignment and the NMS yourself. Each cell below holds a stub with its docstring and
# shapes: fill in its body and run the cell. `check_code` runs your function and the
# package's on the same random inputs, a few kinds of case each, and says whether they
# agree or what differs (an error, the kind of result, the shape, the values, the case
# where they differ, the gradient), never the package's values. As committed the stubs
# are empty, so the checks say so.

# %% [markdown]
# **09.i1**: the bivariate Gaussian NLL with its clipping.

# %%
from mgtr_ref.implement import check_code


def gmm_nll(params, target, mask):
    """params (N, T, 5): mu_x, mu_y, log sigma_x, log sigma_y, rho; target (N, T, 2); mask
    (N, T) bool -> (N,): the negative log-likelihood, log 2 pi included, summed over
    valid steps, with log sigma clipped to [-1.609, 5] and rho to [-0.5, 0.5]. (torch)"""
    ...  # your code here


check_code("09.i1", gmm_nll)

# %% [markdown]
# **09.i2**: hard assignment to the nearest intention goal.

# %%
def nearest_goal(goals, future, mask):
    """goals (B, K, 2), future (B, T, 4) true x, y, vx, vy, mask (B, T) bool -> (B,)
    int64: the goal nearest to each sample's last valid true position. (torch)"""
    ...  # your code here


check_code("09.i2", nearest_goal)

# %% [markdown]
# **09.i3**: greedy non-maximum suppression of endpoints.

# %%
def nms(probs, endpoints, threshold, num_modes):
    """probs (B, K), endpoints (B, K, 2), threshold (B,) m -> (B, num_modes) int64:
    repeatedly pick the most probable mode not yet picked and not within threshold
    of a picked one's endpoint; when none is left, the most probable not yet picked.
    (torch)"""
    ...  # your code here


check_code("09.i3", nms)

# %% [markdown]
# ## Summary
# * Each mode is a sequence of 2-D Gaussians; the GMM loss is their exact negative
#   log-likelihood (checked against `torch.distributions`).
# * Hard assignment trains one mode per example; the classifier learns which.
# * Greedy endpoint NMS keeps 6 distinct trajectories, renormalised to probabilities.
# * Scored with the metrics, the tiny model fits its 12 training agents (every or nearly every
#   minFDE under 1 m); generalising to new scenes is a separate question.
#
# ## Exercises
# 1. Train with the best-mode assignment: `cfg = replace(cfg, loss=replace(cfg.loss,
#    assignment="best_mode"))` before `train(cfg, ...)`. How does the loss curve change?
# 2. Set the NMS radius to 10 m for the picture above. How many clusters survive?
# 3. Why are log σ and ρ clipped (see `LOG_SIGMA_RANGE`, `RHO_RANGE`)?
