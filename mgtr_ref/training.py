"""Training and prediction loops for MGTR: simple, seeded, and CPU-first (uses a GPU if asked).

``train(config, data_files, out_dir)`` reads the scenarios, preprocesses them once into a
``SampleCache`` (``out_dir/cache``), computes the intention goals from the training split when
none are given, and runs AdamW with the paper's step schedule, printing a progress bar with the
loss and samples/s. It writes ``out_dir/checkpoint.pt`` (weights, config, goals, loss history)
after every epoch, atomically. ``load_checkpoint`` reads it back with
``torch.load(..., weights_only=True)``; ``predict_files`` runs a checkpoint on scenario files and
returns the project's ``Predictions``.

Deviations from the paper: none in the loop (the schedule is Sec. IV-B's).
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Iterable

import numpy as np
import torch
from tqdm import tqdm

from mgtr_ref.inputs.sample import SampleCache, collate, scene_samples
from mgtr_ref.io import iter_scenarios
from mgtr_ref.model.intention_goals import compute_goals, endpoints_by_type
from mgtr_ref.model.mgtr import MGTR, MGTRConfig
from mgtr_ref.predictions import Predictions
from mgtr_ref.runtime import autocast, resolve_precision
from mgtr_ref.utils import atomic_file, seed_everything


def read_all(files: Iterable) -> list:
    """Every scenario of the given TFRecord files, in order."""
    return [s for f in files for s in iter_scenarios(f)]


def learning_rate(config: MGTRConfig, epoch: int) -> float:
    """Sec. IV-B, "decayed by a factor of 0.5 every two epochs after 20 epochs", read as MTR's
    code does: epochs are counted from 0 and the rate halves at the start of epochs
    ``decay_start + decay_every``, ``+ 2 decay_every``, ... (22, 24, 26 and 28 of the paper's 30:
    four halvings)."""
    t = config.train
    steps = max(0, epoch - t.decay_start_epoch) // t.decay_every
    return t.learning_rate * t.decay_factor ** steps


def save_checkpoint(path: Path, model: MGTR, history: list[dict], epoch: int,
                    epochs: int | None = None) -> None:
    """Weights, config, goals and history, written atomically (weights-only loadable), with
    the epochs done and asked for: ``finished`` says whether the run reached them."""
    epochs = epoch if epochs is None else epochs
    state = {"state_dict": model.state_dict(), "config": model.config.to_dict(),
             "goals": model.decoder.goals.cpu(), "history": history, "epoch": epoch,
             "epochs": epochs, "finished": epoch >= epochs}
    with atomic_file(path) as fh:
        torch.save(state, fh)


def load_checkpoint(path, device: str = "cpu") -> MGTR:
    """The model of a checkpoint written by ``train`` (refuses pickled objects)."""
    try:  # mmap: tensors are mapped from the file, so a crafted size cannot allocate memory
        state = torch.load(path, map_location=device, weights_only=True, mmap=True)
    except Exception as exc:  # noqa: BLE001 (torch raises several kinds)
        raise ValueError(f"{path}: not a weights-only MGTR checkpoint: {exc}") from exc
    try:
        model = MGTR(MGTRConfig.from_dict(state["config"]), state["goals"])
        model.load_state_dict(state["state_dict"])
    except (KeyError, TypeError, RuntimeError, ValueError, AssertionError) as exc:
        raise ValueError(f"{path}: not an MGTR checkpoint of this version of mgtr_ref "
                         f"({type(exc).__name__}: {str(exc)[:200]})") from exc
    model.history = state.get("history", [])
    model.checkpoint_info = {"epoch": state.get("epoch"), "epochs": state.get("epochs"),
                             "finished": state.get("finished", True)}
    return model.to(device).eval()


def _goals(config: MGTRConfig, scenarios) -> np.ndarray:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        goals = compute_goals(endpoints_by_type(scenarios), config.decoder.num_goals,
                              config.train.seed)
    for w in caught:
        tqdm.write(f"goals: {w.message}")
    return goals


def train(config: MGTRConfig, data_files, out_dir, goals: np.ndarray | None = None,
          device: str = "cpu", epochs: int | None = None, progress: bool = True,
          precision: str = "fp32") -> MGTR:
    """Train MGTR on the scenarios of ``data_files`` (module docstring); returns the model.

    ``precision``: "fp32", "bf16" or "auto" (``mgtr_ref.runtime``); the choice is printed.
    Runs with ``torch.use_deterministic_algorithms``: the CPU kernels that accumulate
    gradients through indices (the kNN gathers) otherwise add in a thread-dependent order,
    and two runs with one seed drift apart by about 1e-4 within two epochs."""
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    try:
        return _train(config, data_files, out_dir, goals, device, epochs, progress, precision)
    finally:
        torch.use_deterministic_algorithms(previous)


def _train(config: MGTRConfig, data_files, out_dir, goals, device: str, epochs: int | None,
           progress: bool, precision: str) -> MGTR:
    chosen = resolve_precision(precision, device)
    if progress:
        tqdm.write(f"precision: {chosen.name} ({chosen.reason})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = read_all(data_files)
    cache = SampleCache(out / "cache", config.inputs)
    samples = [s for scenario in scenarios for s in cache.samples(scenario)]
    if not samples:
        raise ValueError(f"{', '.join(map(str, data_files))}: no agents to predict")
    if progress:
        tqdm.write(f"data: {len(scenarios)} scene(s), {len(samples)} agent(s) to predict")
    # Seeded after preprocessing: a cold cache (which loads the LiDAR extractor and so draws
    # from torch's generator) and a warm one give the same weights and sample order.
    rng = seed_everything(config.train.seed)
    model = MGTR(config, _goals(config, scenarios) if goals is None else goals).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=config.train.learning_rate,
                            weight_decay=config.train.weight_decay)
    history: list[dict] = []
    size = config.train.batch_size
    for epoch in range(epochs or config.train.epochs):  # one pass over the samples each
        for group in opt.param_groups:
            group["lr"] = learning_rate(config, epoch)
        order = rng.permutation(len(samples))
        model.train()
        bar = tqdm(range(0, len(order), size), desc=f"epoch {epoch + 1}", disable=not progress,
                   leave=False)
        total, count, start = 0.0, 0, time.perf_counter()
        for i in bar:
            batch = collate([samples[j] for j in order[i: i + size]], config.inputs).to(device)
            with autocast(chosen, device):
                loss = model.loss(batch)
            opt.zero_grad()
            loss["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.train.grad_clip)
            opt.step()
            n = len(batch.scenario_id)
            total, count = total + float(loss["total"].detach()) * n, count + n
            bar.set_postfix(loss=f"{float(loss['total'].detach()):.1f}",
                            samples_per_s=f"{count / (time.perf_counter() - start):.1f}")
        history.append({"epoch": epoch + 1, "loss": total / count,
                        "samples_per_s": count / (time.perf_counter() - start)})
        save_checkpoint(out / "checkpoint.pt", model, history, epoch + 1,
                        epochs or config.train.epochs)
    model.history = history
    return model.eval()


def predict_scenarios(model: MGTR, scenarios, batch_size: int = 16,
                      precision: str = "fp32") -> Predictions:
    """6 world-frame trajectories per agent to predict of every scenario, with probabilities
    (``precision`` as in ``train``)."""
    cfg = model.config.inputs
    samples = [s for scenario in scenarios for s in scene_samples(scenario, cfg)]
    device = next(model.parameters()).device
    chosen = resolve_precision(precision, device)
    with autocast(chosen, device):
        parts = [model.predict(collate(samples[i: i + batch_size], cfg).to(device))
                 for i in range(0, len(samples), batch_size)]
    return Predictions(np.concatenate([p.scenario_id for p in parts]),
                       np.concatenate([p.track_id for p in parts]),
                       np.concatenate([p.trajectory for p in parts]),
                       np.concatenate([p.score for p in parts]),
                       track_index=np.concatenate([p.track_index for p in parts]))
