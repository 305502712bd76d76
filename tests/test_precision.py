"""Precision and threads (``mgtr_ref.runtime``): the choice of bf16, and that bf16 computes the
same training as fp32 within the stated tolerance."""
from dataclasses import replace
import warnings

import numpy as np
import pytest
import torch

from mgtr_ref import runtime
from mgtr_ref.cli_model import PRECISIONS as CLI_PRECISIONS
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.io import read_scenarios
from mgtr_ref.model.intention_goals import compute_goals, endpoints_by_type
from mgtr_ref.model.mgtr import MGTR
from mgtr_ref.model.mgtr import tiny as tiny_preset
from mgtr_ref.runtime import Precision, autocast, resolve_precision

SAMPLES = "data_samples/handmade_intersection.tfrecord"


def tiny():
    """The tiny preset in batches of 4 (it trains full-batch): these tests need several steps
    an epoch."""
    cfg = tiny_preset()
    return replace(cfg, train=replace(cfg.train, batch_size=4))


def test_auto_picks_bf16_only_where_it_is_native(monkeypatch):
    monkeypatch.setattr(runtime, "_cpu_flags", lambda: {"avx2", "fma"})
    assert resolve_precision("auto", "cpu").name == "fp32"
    assert "no native bf16" in resolve_precision("auto", "cpu").reason
    monkeypatch.setattr(runtime, "_cpu_flags", lambda: {"avx512f", "amx_bf16"})
    chosen = resolve_precision("auto", "cpu")
    assert chosen.name == "bf16" and "amx_bf16" in chosen.reason
    assert resolve_precision("fp32", "cpu").autocast_dtype is None
    assert resolve_precision("bf16", "cpu").autocast_dtype == torch.bfloat16
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision("fp16", "cpu")
    assert CLI_PRECISIONS == runtime.PRECISIONS


def test_threads_follow_the_available_cores():
    before = torch.get_num_threads()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # a busy CI machine may warn
            assert runtime.configure_threads() == runtime.available_cores()
        assert torch.get_num_threads() == runtime.available_cores()
    finally:
        torch.set_num_threads(before)


def test_deterministic_context_sets_and_restores_both_settings():
    """Training runs with deterministic kernels but without the NaN fill of new tensors, and
    leaves torch as it found it, also when the run raises."""
    fill = torch.utils.deterministic
    assert not torch.are_deterministic_algorithms_enabled() and fill.fill_uninitialized_memory
    with pytest.raises(KeyError), runtime.deterministic():
        assert torch.are_deterministic_algorithms_enabled()
        assert not fill.fill_uninitialized_memory
        raise KeyError("a failing run")
    assert not torch.are_deterministic_algorithms_enabled() and fill.fill_uninitialized_memory


@pytest.fixture(scope="module")
def batch_and_goals():
    cfg = tiny()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        goals = compute_goals(endpoints_by_type(read_scenarios(SAMPLES)), cfg.decoder.num_goals)
    scene = read_scenarios(SAMPLES)[0]
    return collate(scene_samples(scene, cfg.inputs), cfg.inputs), goals


def _losses(precision: str, batch, goals, steps: int) -> tuple[np.ndarray, MGTR]:
    torch.manual_seed(0)
    model = MGTR(tiny(), goals)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    out = []
    for _ in range(steps):
        with autocast(Precision(precision, ""), "cpu"):
            loss = model.loss(batch)
        assert all(v.dtype == torch.float32 for v in loss.values())     # losses stay fp32
        opt.zero_grad()
        loss["total"].backward()
        opt.step()
        out.append(loss["total"].item())
    return np.array(out), model


def test_bf16_training_tracks_fp32(batch_and_goals):
    """30 AdamW steps from one seed: every step's loss within 1 % of fp32's. bf16 keeps 8
    mantissa bits (relative rounding 2^-8 = 0.4 % per value); the losses sum thousands of
    values, so their rounding errors average out (measured: 0.06 %), while a wrong cast
    (a loss or an optimiser state in bf16, a missing autocast region) gives several %."""
    batch, goals = batch_and_goals
    fp32, _ = _losses("fp32", batch, goals, 30)
    bf16, model = _losses("bf16", batch, goals, 30)
    assert np.all(np.abs(bf16 - fp32) <= 0.01 * np.abs(fp32)), (fp32, bf16)
    assert all(p.dtype == torch.float32 for p in model.parameters())   # weights stay fp32
    assert bf16[-1] < 0.9 * bf16[0]     # it learns: 0.80 with the kinematic anchor (0.6 line)


def test_bf16_forward_is_close_and_prediction_is_fp32(batch_and_goals):
    """The last layer's K trajectories under bf16 autocast against fp32 (an untrained model,
    whose means lie within ~50 m: bf16's 3 significant digits and 6 layers of rounding allow
    about half a metre), and ``predict`` returns float32 arrays either way."""
    batch, goals = batch_and_goals
    torch.manual_seed(0)
    model = MGTR(tiny(), goals).eval()
    with torch.no_grad():
        exact = model(batch)[1].trajectories[-1][..., :2]
        with autocast(Precision("bf16", ""), "cpu"):
            approx = model(batch)[1].trajectories[-1][..., :2].float()
            predicted = model.predict(batch)
    assert predicted.trajectory.dtype == np.float32 and predicted.score.dtype == np.float32
    error = (approx - exact).abs()
    assert error.max() < 0.5 and error.mean() < 0.05, (error.max(), error.mean())
