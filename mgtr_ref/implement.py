"""Implement-it exercises: the student writes a piece of the model, the package checks it.

    from mgtr_ref.implement import check_code, stub_of
    def masked_max(x, mask):
        ...                          # the student's code
    check_code("03.i1", masked_max)  # "03.i1: right" or what differs, returns True or False

Each exercise names a function of the package and a generator of random inputs. The check
runs the student's function and the package's on the same inputs, a few cases each, and
compares: that it returns at all, the kind of result (tensor, array, number), its shape, its
values and, for the functions training differentiates, the gradient of a random weighting of
the result with respect to each float tensor input. Cases are labelled ("every entry valid",
"some entries masked", "parameters beyond the clipping range", ...), so that a function that
is right in one kind of case and wrong in another is told which: the usual slip is the mask.
The check never prints the package's values, only where the student's differ and by how much.

``TASKS`` lists them; ``stub_of(id)`` prints the signature and docstring a notebook's stub
starts from. The worked solutions live with the other exercises' in the teacher's folder of
the book (``book/teacher/solutions.py``), and a test runs every one through its check.

Deviations from the paper: none (teaching material).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch


@dataclass(frozen=True)
class Case:
    """One call: its label (what kind of input it is) and its arguments."""

    label: str
    args: tuple


@dataclass(frozen=True)
class Task:
    """One implement-it exercise (module docstring)."""

    id: str
    title: str
    signature: str               # the stub's first line
    doc: str                     # the stub's docstring: what to compute, with shapes
    reference: Callable          # the package's answer, called like the student's function
    cases: Callable[[np.random.Generator], list[Case]]
    gradient: bool = False       # compare gradients w.r.t. the float tensor arguments
    tolerance: float = 1e-5      # relative and absolute, on values and gradients
    normalise: Callable | None = None  # result -> comparable form (e.g. sorted rows)


# --- the package's answers, in the stubs' signatures ------------------------------------

def _masked_max(x, mask):
    from mgtr_ref.model.polyline_encoder import masked_max
    return masked_max(x, mask)


def _to_agent_frame(points, origin, heading):
    from mgtr_ref.inputs.frames import AgentFrame
    return AgentFrame(np.asarray(origin, np.float64), float(heading)).points(points)


def _pool(keys, features, factor):
    from mgtr_ref.inputs.lidar_voxels import pool
    return pool(keys, features, factor)


def _search_centre(position, heading, velocity, config):
    from mgtr_ref.inputs.context_search import search_centre
    return search_centre(position, heading, velocity, config)


def _nearest_tokens(token_xy, centre, count):
    from mgtr_ref.inputs.context_search import nearest_tokens
    return nearest_tokens(token_xy, centre, count)


def _masked_softmax(scores, valid):
    from mgtr_ref.model.attention import masked_softmax
    return masked_softmax(scores, valid)


def _knn_attention_head(q, k, v, index, valid):
    from mgtr_ref.model.attention import masked_attention
    keys, values = k[index], v[index]                                    # (N, K, d)
    return masked_attention(q[:, None], keys, values, valid[:, None])[:, 0]


def _sine_encoding(xy, dim):
    from mgtr_ref.model.positional_encoding import sine_encoding
    return sine_encoding(xy, dim)


def _gmm_nll(params, target, mask):
    from mgtr_ref.model.losses import gmm_nll
    return gmm_nll(params, target, mask)


def _nearest_goal(goals, future, mask):
    from mgtr_ref.model.losses import assign_modes
    return assign_modes("nearest_goal", goals, None, future, mask)


def _nms(probs, endpoints, threshold, num_modes):
    from mgtr_ref.model.inference import nms
    return nms(probs, endpoints, threshold, num_modes)


def _average_precision(confidence, is_tp, num_gt):
    from mgtr_ref.metrics.average_precision import average_precision
    keys = np.zeros(len(confidence), np.int64)
    return float(average_precision(keys, np.asarray(confidence, np.float32),
                                   np.asarray(is_tp, bool), np.array([num_gt]))[0])


# --- random inputs ------------------------------------------------------------------------

def _t(rng, *shape, scale=1.0) -> torch.Tensor:
    return torch.from_numpy(rng.normal(0, scale, shape).astype(np.float32))


def _max_cases(rng):
    x = _t(rng, 3, 7, 5)
    some = torch.from_numpy(rng.random((3, 7)) < 0.6)
    some[0] = False                                     # a polyline without a valid point
    some[1, 0] = True
    return [Case("every point valid", (x, torch.ones(3, 7, dtype=torch.bool))),
            Case("some points masked", (x - 3.0, some))]


def _frame_cases(rng):
    pts = rng.normal(0, 30, (6, 3))
    return [Case("heading 0", (pts, rng.normal(0, 10, 3), 0.0)),
            Case("a turned agent", (pts, rng.normal(0, 10, 3), float(rng.uniform(-3, 3)))),
            Case("points of any leading shape", (pts.reshape(2, 3, 3), rng.normal(0, 5, 3),
                                                 1.2))]


def _pool_cases(rng):
    keys = rng.integers(-6, 6, (40, 3))
    keys = np.unique(keys, axis=0)
    feats = rng.normal(0, 1, (len(keys), 4)).astype(np.float32)
    return [Case("factor 2", (keys, feats, 2)), Case("factor 4", (keys, feats, 4)),
            Case("negative keys, factor 3", (keys - 7, feats, 3))]


def _sorted_rows(result):
    keys, feats = result
    order = np.lexsort(np.asarray(keys).T[::-1])
    return np.asarray(keys)[order], np.asarray(feats)[order]


def _centre_cases(rng):
    from mgtr_ref.inputs.config import InputConfig
    moving = InputConfig(search_horizon=float(rng.uniform(2, 6)))
    fixed = InputConfig(context_search="fixed_offset",
                        fixed_offset=(float(rng.uniform(10, 40)), float(rng.uniform(-3, 3))))
    p, v = rng.normal(0, 50, 2), rng.normal(0, 8, 2)
    h = float(rng.uniform(-3, 3))
    return [Case("motion-aware search", (p, h, v, moving)),
            Case("motion-aware search, standing still", (p, h, np.zeros(2), moving)),
            Case("fixed offset", (p, h, v, fixed))]


def _nearest_cases(rng):
    xy = rng.uniform(-50, 50, (30, 2))
    return [Case("fewer tokens kept than there are", (xy, rng.normal(0, 10, 2), 8)),
            Case("more asked for than there are", (xy[:5], np.zeros(2), 8)),
            Case("no tokens", (np.zeros((0, 2)), np.zeros(2), 4))]


def _softmax_cases(rng):
    s = _t(rng, 2, 4, 6, scale=3.0)
    some = torch.from_numpy(rng.random((2, 4, 6)) < 0.5)
    some[0, 0] = False                                  # a query with no allowed key
    some[0, 1] = True
    return [Case("every key allowed", (s, torch.ones(2, 4, 6, dtype=torch.bool))),
            Case("some keys masked", (s, some))]


def _knn_cases(rng):
    n, kk, d = 9, 4, 8
    q, k, v = _t(rng, n, d), _t(rng, n, d), _t(rng, n, d)
    index = torch.from_numpy(rng.integers(0, n, (n, kk)))
    some = torch.from_numpy(rng.random((n, kk)) < 0.7)
    some[:, 0] = True
    return [Case("every neighbour valid", (q, k, v, index, torch.ones(n, kk, dtype=torch.bool))),
            Case("some neighbours invalid", (q, k, v, index, some))]


def _sine_cases(rng):
    return [Case("dim 16", (_t(rng, 5, 2, scale=40.0), 16)),
            Case("dim 64, leading shape (2, 3)", (_t(rng, 2, 3, 2, scale=80.0), 64))]


def _gmm_cases(rng):
    t = 6
    inside = torch.cat([_t(rng, 4, t, 2, scale=2.0), _t(rng, 4, t, 2, scale=0.5),
                        _t(rng, 4, t, 1, scale=0.2)], -1)
    beyond = inside.clone()
    beyond[..., 2:4] = _t(rng, 4, t, 2, scale=6.0)     # log σ beyond [-1.609, 5]
    beyond[..., 4] = _t(rng, 4, t, scale=2.0)           # ρ beyond [-0.5, 0.5]
    target = _t(rng, 4, t, 2, scale=3.0)
    mask = torch.from_numpy(rng.random((4, t)) < 0.7)
    every = torch.ones(4, t, dtype=torch.bool)
    return [Case("parameters within the clipping range", (inside, target, every)),
            Case("some steps masked", (inside, target, mask)),
            Case("parameters beyond the clipping range", (beyond, target, every))]


def _goal_cases(rng):
    goals = _t(rng, 5, 6, 2, scale=20.0)
    future = _t(rng, 5, 10, 4, scale=20.0)
    every = torch.ones(5, 10, dtype=torch.bool)
    tail = every.clone()
    tail[:, 6:] = False                                  # the last valid step is step 5
    tail[2, 3:] = False
    return [Case("every step valid", (goals, future, every)),
            Case("the last steps not valid", (goals, future, tail))]


def _nms_cases(rng):
    b, k = 3, 8
    probs = torch.softmax(_t(rng, b, k, scale=2.0), -1)
    ends = _t(rng, b, k, 2, scale=4.0)
    crowded = ends * 0.1                                  # all within 1 m: most suppressed
    return [Case("spread endpoints", (probs, ends, torch.full((b,), 2.5), 4)),
            Case("crowded endpoints (fewer survive than asked)",
                 (probs, crowded, torch.full((b,), 2.5), 4))]


def _ap_cases(rng):
    conf = rng.permutation(20).astype(np.float32) / 20
    tp = rng.random(20) < 0.5
    tied = np.round(conf * 4) / 4
    return [Case("distinct confidences", (conf, tp, int(tp.sum()) + 3)),
            Case("tied confidences", (tied, tp, int(tp.sum()) + 1)),
            Case("no true positive", (conf, np.zeros(20, bool), 5))]


TASKS = {t.id: t for t in (
    Task("03.i1", "masked max-pool of a polyline's point features",
         "def masked_max(x, mask):",
         "Max over the points of the valid ones: x (..., N, C) float, mask (..., N) bool ->\n"
         "(..., C). A polyline without a valid point gives zeros. (torch)",
         _masked_max, _max_cases, gradient=True),
    Task("03.i2", "world positions into a target agent's frame",
         "def to_agent_frame(points, origin, heading):",
         "points (..., 3) world xyz, origin (3,) the agent's position, heading (rad, CCW\n"
         "from +x) -> (..., 3) float32: the agent at the origin, facing +x. (numpy)",
         _to_agent_frame, _frame_cases),
    Task("05.i1", "average-pooling voxels to a coarser granularity (Eq. 2)",
         "def pool(keys, features, factor):",
         "keys (V, 3) int voxel indices (x, y, height bin), features (V, F) float32 ->\n"
         "(pooled keys (V', 3), features (V', F) float32): every factor x factor block of\n"
         "cells in x and y (height bins apart) averages the voxels it holds. Rows in any\n"
         "order. (numpy)",
         _pool, _pool_cases, normalise=_sorted_rows),
    Task("06.i1", "the search centre, motion-aware and fixed-offset",
         "def search_centre(position, heading, velocity, config):",
         "(2,) world xy where the agent looks for its map tokens: position + tau v with\n"
         "config.context_search == 'motion_aware' (tau = config.search_horizon), or\n"
         "config.fixed_offset (ahead, left) turned by the heading. (numpy)",
         _search_centre, _centre_cases),
    Task("06.i2", "the nearest tokens to the centre",
         "def nearest_tokens(token_xy, centre, count):",
         "Indices of the count tokens nearest to centre (ground-plane distance), nearest\n"
         "first: token_xy (T, 2), centre (2,) -> (min(T, count),) int64. (numpy)",
         _nearest_tokens, _nearest_cases),
    Task("07.i1", "masked softmax",
         "def masked_softmax(scores, valid):",
         "Softmax over the last dim of the allowed keys only: scores (..., Q, S), valid\n"
         "(..., Q, S) bool -> (..., Q, S); a query with no allowed key gets all zeros.\n"
         "(torch)",
         _masked_softmax, _softmax_cases, gradient=True),
    Task("07.i2", "one head of k-nearest-neighbour attention (Eq. 3)",
         "def knn_attention_head(q, k, v, index, valid):",
         "Each token attends to its K neighbours only: q, k, v (N, d); index (N, K) the\n"
         "neighbours' rows; valid (N, K) bool -> (N, d): softmax over the valid neighbours\n"
         "of q . k / sqrt(d), times their v. (torch)",
         _knn_attention_head, _knn_cases, gradient=True),
    Task("07.i3", "the sine positional encoding",
         "def sine_encoding(xy, dim):",
         "(..., 2) positions in metres -> (..., dim), dim divisible by 4: for y then x, dim/2\n"
         "channels alternating sin and cos of 2 pi p / 10000^(2 floor(j/2) / (dim/2)),\n"
         "j = 0 .. dim/2 - 1, the sines at even j and the cosines at odd j; [PE(y), PE(x)].\n"
         "(torch)",
         _sine_encoding, _sine_cases, tolerance=1e-4),
    Task("09.i1", "the bivariate Gaussian NLL with its clipping",
         "def gmm_nll(params, target, mask):",
         "params (N, T, 5): mu_x, mu_y, log sigma_x, log sigma_y, rho; target (N, T, 2); mask\n"
         "(N, T) bool -> (N,): the negative log-likelihood, log 2 pi included, summed over\n"
         "valid steps, with log sigma clipped to [-1.609, 5] and rho to [-0.5, 0.5]. (torch)",
         _gmm_nll, _gmm_cases, gradient=True, tolerance=1e-4),
    Task("09.i2", "hard assignment to the nearest intention goal",
         "def nearest_goal(goals, future, mask):",
         "goals (B, K, 2), future (B, T, 4) true x, y, vx, vy, mask (B, T) bool -> (B,)\n"
         "int64: the goal nearest to each sample's last valid true position. (torch)",
         _nearest_goal, _goal_cases),
    Task("09.i3", "greedy non-maximum suppression of endpoints",
         "def nms(probs, endpoints, threshold, num_modes):",
         "probs (B, K), endpoints (B, K, 2), threshold (B,) m -> (B, num_modes) int64:\n"
         "repeatedly pick the most probable mode not yet picked and not within threshold\n"
         "of a picked one's endpoint; when none is left, the most probable not yet picked.\n"
         "(torch)",
         _nms, _nms_cases),
    Task("10.i1", "average precision of one bucket",
         "def average_precision(confidence, is_tp, num_gt):",
         "confidence (S,), is_tp (S,) bool, num_gt ground truths -> float: sort by confidence\n"
         "(false positives first on ties), precision and recall at each sample, and sum\n"
         "p (r - r_prev) over the points of the precision envelope (each point whose\n"
         "precision is above every later one's, and the last). (numpy)",
         _average_precision, _ap_cases, tolerance=1e-6),
)}


def stub_of(task: str) -> str:
    """The signature and docstring a notebook's stub starts from."""
    t = _get(task)
    doc = "\n    ".join(t.doc.splitlines())
    return f'{t.signature}\n    """{doc}"""\n    ...'


def _get(task: str) -> Task:
    if task not in TASKS:
        raise KeyError(f"no implement-it exercise {task!r}; there are: "
                       f"{', '.join(sorted(TASKS))}")
    return TASKS[task]


def _clone(value, grad: bool):
    if isinstance(value, torch.Tensor):
        out = value.detach().clone()
        return out.requires_grad_(grad and out.is_floating_point())
    if isinstance(value, np.ndarray):
        return value.copy()
    return value                    # numbers and frozen configs: nothing to copy


def _kind(value) -> str:
    if isinstance(value, torch.Tensor):
        return "a tensor"
    if isinstance(value, np.ndarray):
        return "an array"
    if isinstance(value, tuple):
        return f"a tuple of {len(value)}"
    if isinstance(value, (int, float, np.number)):
        return "a number"
    return f"a {type(value).__name__}"


def _parts(value) -> list:
    return list(value) if isinstance(value, tuple) else [value]


def _numbers(value) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().double().numpy()
    return np.asarray(value, np.float64)


def _differ(got, want, tol: float) -> str:
    """'' if equal within ``tol``, else how: shape, then values (never the expected ones)."""
    g, w = _numbers(got), _numbers(want)
    if g.shape != w.shape:
        return f"shape {tuple(g.shape)} where {tuple(w.shape)} is expected"
    bad = ~np.isclose(g, w, rtol=tol, atol=tol, equal_nan=True)
    if bad.any():
        gap = np.abs(g - w)[bad]
        gap = gap[np.isfinite(gap)]
        largest = f", largest difference {gap.max():.3g}" if len(gap) else ""
        return f"{int(bad.sum())} of {bad.size} values differ{largest}"
    return ""


def _compare(task: Task, case: Case, student: Callable) -> str:
    """'' if the student's function agrees with the package's on ``case``, else what differs."""
    want_args = tuple(_clone(a, task.gradient) for a in case.args)
    got_args = tuple(_clone(a, task.gradient) for a in case.args)
    want = task.reference(*want_args)
    try:
        got = student(*got_args)
    except NotImplementedError:
        return "not written yet (it raises NotImplementedError)"
    except Exception as error:  # the student's code: report any failure, do not raise
        return f"raised {type(error).__name__}: {error}"
    if got is None:
        return "returned None: write the function's body"
    if _kind(got) != _kind(want) and not (_kind(want) == "a number"
                                           and np.ndim(_numbers(got)) == 0):
        return f"returns {_kind(got)} where {_kind(want)} is expected"
    if task.normalise is not None:
        try:
            got, want = task.normalise(got), task.normalise(want)
        except Exception as error:  # a result of the wrong structure
            return f"its result cannot be read: {type(error).__name__}: {error}"
    for n, (g, w) in enumerate(zip(_parts(got), _parts(want), strict=True)):
        how = _differ(g, w, task.tolerance)
        if how:
            return how if len(_parts(want)) == 1 else f"output {n}: {how}"
    if task.gradient:
        return _gradient(task, want, got, want_args, got_args)
    return ""


def _gradient(task: Task, want, got, want_args, got_args) -> str:
    """Compare the gradients of one random weighting of the result."""
    if not isinstance(got, torch.Tensor) or not got.requires_grad:
        return "the values are right, but no gradient flows back to the inputs"
    weight = torch.from_numpy(np.random.default_rng(1).normal(0, 1, want.shape)
                              .astype(np.float32))
    (want * weight).sum().backward()
    (got * weight).sum().backward()
    for n, (a, b) in enumerate(zip(want_args, got_args, strict=True)):
        if isinstance(a, torch.Tensor) and a.requires_grad:
            if b.grad is None:
                return f"the values are right, but argument {n} gets no gradient"
            how = _differ(b.grad, a.grad, task.tolerance)
            if how:
                return f"the values are right, but the gradient of argument {n}: {how}"
    return ""


def verdict(task: str, student: Callable, seed: int = 0) -> tuple[bool, str]:
    """(right?, the message ``check_code`` prints)."""
    t = _get(task)
    if not callable(student):
        return False, f"{t.id}: pass the function itself, not {student!r}"
    torch.manual_seed(seed)
    cases = t.cases(np.random.default_rng(seed))
    failed = [(c.label, how) for c in cases if (how := _compare(t, c, student))]
    if not failed:
        return True, f"{t.id}: right ({len(cases)} cases: {'; '.join(c.label for c in cases)})"
    passed = [c.label for c in cases if c.label not in {label for label, _ in failed}]
    label, how = failed[0]
    message = f"{t.id}: not yet. With {label}: {how}"
    if passed:
        message += f". (Right with {'; '.join(passed)}: look at what differs in this case.)"
    return False, message


def check_code(task: str, student: Callable) -> bool:
    """Print whether ``student`` computes what the package's function does, or what differs."""
    right, message = verdict(task, student)
    print(message)
    return right


__all__ = ["TASKS", "Task", "check_code", "stub_of", "verdict"]
