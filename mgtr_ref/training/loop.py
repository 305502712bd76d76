"""The training loop of MGTR: seeded, resumable, CPU-first (a GPU if asked), one process or
several under torchrun.

``train(config, data_files, out_dir)`` runs, in order:

1. **Data** (``mgtr_ref.training.data``): the cache entries of the training scenes and their
   8 s endpoints, from which the intention goals are fitted (K-means) unless given.
2. **Epochs**: AdamW with the paper's step schedule (``learning_rate``); the batches of epoch
   ``e`` are a permutation of ``(seed, e)`` alone (``epoch_batches``).
3. **Validation** after every epoch on ``val_files`` with the official metrics, keeping
   ``best.pt`` (highest average mAP).
4. **Checkpoints** (``mgtr_ref.training.checkpoints``): ``last.pt`` after every epoch and every
   ``checkpoint_every`` steps, so that ``resume=True`` continues bit-identically on the CPU.
5. **The run log** (``mgtr_ref.run_log``): one JSON line per epoch and per intermediate
   checkpoint in ``metrics.jsonl`` (``kind``, ``epoch``, ``step``, ``lr``, ``loss``: each term's
   mean over the epoch so far, ``samples_per_s``, and ``val`` where validated), mirrored to
   TensorBoard.
6. **Test scores** where ``test_files`` are given: the last checkpoint predicts the test
   scenes and writes ``test_predictions.npz`` and ``test_metrics.json``
   (``mgtr_ref.training.predict.score_run``).

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: none in the loop (the schedule is Sec. IV-B's); batches count
agents, not scenes (deviations table).
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from mgtr_ref.distributed import Group
from mgtr_ref.inputs.sample import collate
from mgtr_ref.io.atomic import locked_folder
from mgtr_ref.inputs.sample_cache import SampleCache
from mgtr_ref.metrics.config import METRICS
from mgtr_ref.metrics.evaluate import evaluate_predictions
from mgtr_ref.model.mgtr import MGTR, MGTRConfig, TrainConfig
from mgtr_ref.run_log import TensorBoardLog, append_record, truncate_after
from mgtr_ref.runtime import autocast, deterministic, resolve_precision
from mgtr_ref.training.checkpoints import RUN_DIRS, RUN_FILES, resume_state, save_checkpoint
from mgtr_ref.training.data import (SampleDataset, epoch_batches, goals_from, prepare,
                                    sample_memory)
from mgtr_ref.training.predict import concatenate_predictions, predict_samples, score_run
from mgtr_ref.utils import seed_everything


def learning_rate(config: MGTRConfig, epoch: int) -> float:
    """Sec. IV-B, "decayed by a factor of 0.5 every two epochs after 20 epochs", read as MTR's
    code does: epochs are counted from 0 and the rate halves at the start of epochs
    ``decay_start + decay_every``, ``+ 2 decay_every``, ... (22, 24, 26 and 28 of the paper's 30:
    four halvings)."""
    t = config.train
    steps = max(0, epoch - t.decay_start_epoch) // t.decay_every
    return t.learning_rate * t.decay_factor ** steps


def optimizer(model: torch.nn.Module, train: TrainConfig, device) -> torch.optim.AdamW:
    """AdamW of Sec. IV-B. On CPU and CUDA torch's fused kernel, the same update as the loop
    over parameters (equal to 1e-10 per step) in one call instead of about ten small ones per
    parameter tensor: 3.4 vs 10.7 ms a step for the ``small`` model on 2 cores, 5.9 vs 19.8
    for ``laptop``."""
    fused = torch.device(device).type in ("cpu", "cuda")
    return torch.optim.AdamW(model.parameters(), lr=train.learning_rate,
                             weight_decay=train.weight_decay, fused=fused)


def train(config: MGTRConfig, data_files, out_dir, goals: np.ndarray | None = None,
          device: str = "cpu", epochs: int | None = None, progress: bool = True,
          precision: str = "fp32", val_files=None, val_scenes: int | None = None,
          resume: bool = False, checkpoint_every: int | None = None,
          cache_dir=None, workers: int = 0, scenes: int | None = None,
          test_files=None, test_scenes: int | None = None,
          sample_memory: int | None = None) -> MGTR:
    """Train MGTR on the scenarios of ``data_files`` (module docstring); returns the model.

    ``precision``: "fp32", "bf16" or "auto" (``mgtr_ref.runtime``); the choice is printed.
    ``val_files``: scored with the official metrics after every epoch (the first
    ``val_scenes``); ``best.pt`` keeps the epoch of the highest average mAP. ``resume``:
    continue from ``out_dir/last.pt`` (bit-exact on CPU). ``checkpoint_every``: also write
    ``last.pt`` every that many steps. ``cache_dir``: the sample cache (default
    ``out_dir/cache``; content-keyed, so runs may share one). ``workers``: DataLoader workers.
    ``scenes``: train on the first that many scenes of ``data_files`` only. ``test_files``:
    score the last checkpoint on their first ``test_scenes`` scenes (all if None).
    ``sample_memory``: bytes of training samples kept in memory after their first read
    (default ``mgtr_ref.training.data.sample_memory()``, an eighth of the machine's; none
    with DataLoader ``workers``).
    Runs in ``mgtr_ref.runtime.deterministic()``: the CPU kernels that accumulate
    gradients through indices (the kNN gathers) otherwise add in a thread-dependent order,
    and two runs with one seed drift apart by about 1e-4 within two epochs."""
    with deterministic(), _one_writer(out_dir):
        run = _Run(config, data_files, out_dir, goals, device, epochs, progress, precision,
                   val_files, val_scenes, resume, checkpoint_every, cache_dir, workers,
                   scenes, sample_memory)
        model = run.run()
        if test_files:
            run.score(test_files, test_scenes)
        return model


def _one_writer(out_dir):
    """The run folder's lock (``mgtr_ref.io.atomic.locked_folder``), held by the process that
    writes it: the only one, or torchrun's rank 0."""
    if int(os.environ.get("RANK", "0")) != 0:
        return contextlib.nullcontext()
    return locked_folder(out_dir, "mgtr-ref train")


class NonFiniteLoss(ValueError):
    """The training loss became NaN or infinite (said in one line by the command line)."""


class _LossOf(torch.nn.Module):
    """``model.loss`` as a module's forward, so that DistributedDataParallel can wrap it."""

    def __init__(self, model: MGTR):
        super().__init__()
        self.model = model

    def forward(self, batch) -> dict[str, torch.Tensor]:
        return self.model.loss(batch)


class _Run:
    """One training run: its data, model, optimiser, logs and checkpoints."""

    def __init__(self, config, data_files, out_dir, goals, device, epochs, progress,
                 precision, val_files, val_scenes, resume, checkpoint_every, cache_dir,
                 workers, scenes=None, memory=None):
        self.group = Group.from_environment(device)       # torchrun's processes, or one
        if self.group.world > 1 and torch.device(device).type == "cuda":
            device = f"cuda:{torch.cuda.current_device()}"
        self.config, self.device, self.progress = config, device, progress and self.group.main
        self.chosen = resolve_precision(precision, device)
        self.say(f"precision: {self.chosen.name} ({self.chosen.reason})")
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.epochs = epochs or config.train.epochs
        self.checkpoint_every, self.workers = checkpoint_every, workers
        self.cache = SampleCache(Path(cache_dir) if cache_dir else self.out / "cache",
                                 config.inputs)
        if not self.group.main:
            self.group.barrier()                         # rank 0 fills the cache first
        endpoints = self._prepare(data_files, val_files, val_scenes, scenes, memory)
        if self.group.main:
            self.group.barrier()
        # Seeded after preprocessing: a cold cache (which loads the LiDAR extractor and so
        # draws from torch's generator) and a warm one give the same weights.
        seed_everything(config.train.seed)
        goals = (goals_from(config, endpoints, self.say if self.group.world > 1 else
                            tqdm.write) if goals is None else goals)
        self.model = MGTR(config, goals).to(device)
        self.loss_of = _LossOf(self.model)
        if self.group.world > 1:
            self.say(f"data parallel: {self.group.world} processes")
            self.loss_of = torch.nn.parallel.DistributedDataParallel(self.loss_of)
            torch.manual_seed(config.train.seed + self.group.rank)   # dropout differs by rank
        self.opt = optimizer(self.model, config.train, device)
        self.history: list[dict] = []
        self.epoch, self.step_in_epoch, self.step, self.best = 0, 0, 0, -math.inf
        self.sums: dict[str, float] = {}                # loss terms x samples, this epoch
        self.count = 0                                  # samples, this epoch
        if resume:
            self._resume()
        elif self.group.main:
            for name in RUN_FILES:
                (self.out / name).unlink(missing_ok=True)
            for name in RUN_DIRS:
                shutil.rmtree(self.out / name, ignore_errors=True)
        # Events after the checkpoint are purged, as _resume truncates metrics.jsonl.
        self.board = (TensorBoardLog(self.out, purge_step=self.step + 1 if resume else None)
                      if self.group.main else None)

    def _prepare(self, data_files, val_files, val_scenes, scenes, memory):
        """The training dataset and the validation samples and scenes (``self.data``,
        ``self.val``); returns the training endpoints for the goals."""
        entries, endpoints, _ = prepare(data_files, self.cache, self.progress, limit=scenes,
                                        workers=self.workers)
        named = ", ".join(map(str, data_files))
        if scenes is not None and len(entries) < scenes:
            raise ValueError(f"{named}: {len(entries)} scene(s), fewer than the {scenes} "
                             f"asked for")
        keep = 0 if self.workers else sample_memory() if memory is None else memory
        self.data = SampleDataset(entries, keep)
        if not len(self.data):
            raise ValueError(f"{named}: no agents to predict")
        self.say(f"data: {len(entries)} scene(s), {len(self.data)} agent(s) to predict")
        self.val = None
        if val_files:
            self.val = self._scenes_and_samples(val_files, val_scenes, "validation")
            if not self.val[0]:
                raise ValueError(f"--val {', '.join(map(str, val_files))}: no agents to "
                                 "predict in its scenes (no tracks_to_predict), nothing to "
                                 "validate on")
            self.say(f"validation: {len(self.val[1])} scene(s), {len(self.val[0])} agent(s)")
        return endpoints

    def _scenes_and_samples(self, files, scenes, desc) -> tuple[list, list]:
        """The samples and scenarios of the first ``scenes`` scenes of ``files``, read once."""
        entries, _, scenarios = prepare(files, self.cache, self.progress, desc, scenes,
                                        keep=True, workers=self.workers)
        samples = SampleDataset(entries)
        return [samples[j] for j in range(len(samples))], scenarios

    def say(self, line: str) -> None:
        if self.progress:
            tqdm.write(line)

    def run(self) -> MGTR:
        """Every epoch left (module docstring, steps 2-5)."""
        try:
            while self.epoch < self.epochs:
                record = self._epoch()
                if self.val is not None:
                    record["val"] = self._validate()
                self.history.append({"epoch": self.epoch, "loss": record["loss"].get("total"),
                                     "samples_per_s": record["samples_per_s"],
                                     **({"val_mAP": record["val"]["mAP"]} if "val" in record
                                        else {})})
                self._log({"kind": "epoch", **record})
                if self.val is not None and record["val"]["mAP"] > self.best:
                    self.best = record["val"]["mAP"]
                    self._save(self.out / "best.pt", optimiser=False)
                self._save(self.out / "last.pt")
        finally:
            if self.board is not None:
                self.board.close()
        self.model.history = self.history
        return self.model.eval()

    def _epoch(self) -> dict:
        """The optimiser steps of ``self.epoch`` left (all of them, unless resumed within
        it); returns the epoch's training record."""
        for group in self.opt.param_groups:
            group["lr"] = learning_rate(self.config, self.epoch)
        batches = [b for b in epoch_batches(self.config, len(self.data), self.epoch)
                   if len(b) >= self.group.world]       # each process needs a sample
        weights = [self.group.local_weight(b) for b in batches]
        loader = DataLoader(self.data, batch_sampler=[self.group.shard(b) for b in
                                                      batches[self.step_in_epoch:]],
                            collate_fn=functools.partial(collate, config=self.config.inputs),
                            num_workers=self.workers,
                            pin_memory=torch.device(self.device).type == "cuda")
        self.model.train()
        bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{self.epochs}", leave=False,
                   disable=not self.progress, initial=self.step_in_epoch, total=len(batches))
        start, done = time.perf_counter(), self.count   # sums and count: of this epoch
        rate = lambda: ((self.count - done) * self.group.world      # noqa: E731
                        / (time.perf_counter() - start))
        for batch in bar:
            terms = self._step(batch.to(self.device, non_blocking=True),
                               weights[self.step_in_epoch])
            for key, value in terms.items():
                self.sums[key] = self.sums.get(key, 0.0) + value * len(batch.scenario_id)
            self.count += len(batch.scenario_id)
            self.step_in_epoch += 1
            self.step += 1
            bar.set_postfix(loss=f"{terms['total']:.1f}", samples_per_s=f"{rate():.1f}")
            if (self.checkpoint_every and self.step % self.checkpoint_every == 0
                    and self.step_in_epoch < len(batches)):
                self._log({"kind": "train", **self._train_record(rate())})
                self._save(self.out / "last.pt")
        record = self._train_record(rate())
        self.epoch, self.step_in_epoch, self.sums, self.count = self.epoch + 1, 0, {}, 0
        record["epoch"] = self.epoch
        return record

    def _step(self, batch, weight: float = 1.0) -> dict[str, float]:
        """One optimiser step; ``weight``: this process's share of the batch
        (``mgtr_ref.distributed``; 1 in a single process)."""
        with autocast(self.chosen, self.device):
            loss = self.loss_of(batch)
        terms = {key: float(value.detach()) for key, value in loss.items()}
        self._check_finite(terms)
        self.opt.zero_grad()
        (loss["total"] * weight if weight != 1.0 else loss["total"]).backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.train.grad_clip)
        self.opt.step()
        return terms

    def _check_finite(self, terms: dict[str, float]) -> None:
        """Stop before a non-finite loss reaches the weights, naming the step and the terms
        (every process of torchrun stops together)."""
        bad = 0.0 if math.isfinite(terms["total"]) else 1.0
        if self.group.world > 1:
            bad = self.group.sum({"bad": bad})["bad"]
        if bad:
            parts = ", ".join(f"{k} = {v:.4g}" for k, v in terms.items() if k != "total")
            raise NonFiniteLoss(f"the training loss is {terms['total']} at step "
                                f"{self.step + 1} (epoch {self.epoch + 1}): {parts}; the "
                                "weights were not updated with it, and last.pt holds the "
                                "last finished epoch (a lower learning rate, or fp32?)")

    def _train_record(self, rate) -> dict:
        """Epochs done, steps done, learning rate, this epoch's mean loss terms (over all
        processes), samples/s."""
        sums, count = self._epoch_totals()
        return {"epoch": self.epoch, "step": self.step,
                "lr": self.opt.param_groups[0]["lr"],
                "loss": {key: value / max(count, 1) for key, value in sums.items()},
                "samples_per_s": rate}

    def _epoch_totals(self) -> tuple[dict[str, float], int]:
        """This epoch's loss-term sums (term x samples) and sample count, over all ranks."""
        sums = self.group.sum({**self.sums, " count": float(self.count)})
        return sums, int(sums.pop(" count"))

    def _validate(self) -> dict:
        """Official metrics of the model on the validation scenes: averages and the
        per-type, per-horizon table (``{metric: {"TYPE_VEHICLE_5": value, ...}}``)."""
        samples, scenarios = self.val
        mine = np.array_split(np.arange(len(samples)), self.group.world)[self.group.rank]
        parts = self.group.gather(predict_samples(self.model, [samples[i] for i in mine],
                                                  self.config.train.batch_size))
        out = None
        if self.group.main:                              # scored once, over every part
            metrics = evaluate_predictions(scenarios, concatenate_predictions(parts))
            out = {name: metrics.average(name) for name in METRICS}
            out["by_type_and_horizon"] = metrics.official_dict()
            self.say(f"epoch {self.epoch} validation: " +
                     ", ".join(f"{name} {out[name]:.4f}" for name in METRICS))
        return self.group.broadcast(out)

    def score(self, test_files, test_scenes) -> None:
        """Step 6: ``last.pt`` scored on the test scenes, by rank 0."""
        if self.group.main:
            samples, scenarios = self._scenes_and_samples(test_files, test_scenes, "test")
            score_run(self.out / "last.pt", samples, scenarios, self.chosen.name, self.device)
            self.say(f"scored {len(scenarios)} test scene(s): {self.out / 'test_metrics.json'}")
        self.group.barrier()

    def _log(self, record: dict) -> None:
        """One record to metrics.jsonl and to TensorBoard (``mgtr_ref.run_log``), by rank 0."""
        if self.group.main:
            append_record(self.out, record)
            self.board.record(record)

    def _save(self, path: Path, optimiser: bool = True) -> None:
        """Rank 0 writes; the loss sums and every rank's random state are gathered first."""
        sums, count = self._epoch_totals()
        extra = {"best_mAP": self.best, "step": self.step, "step_in_epoch": self.step_in_epoch,
                 "epoch_sums": sums, "epoch_count": count}
        if optimiser:
            states = self.group.gather(torch.get_rng_state())
            extra.update(optimizer=self.opt.state_dict(), rng_torch=states[0],
                         rng_cuda=(torch.cuda.get_rng_state_all()
                                   if torch.cuda.is_available() else []))
            if self.group.world > 1:
                extra["rng_torch_ranks"] = states
        if self.group.main:
            save_checkpoint(path, self.model, self.history, self.epoch, self.epochs, extra)
        self.group.barrier()                             # written before anyone goes on

    def _resume(self) -> None:
        path = self.out / "last.pt"
        state = resume_state(path, self.device, self.config)
        states = state.get("rng_torch_ranks", [state["rng_torch"]])
        if len(states) != self.group.world:
            raise ValueError(f"--resume: {path} was written by {len(states)} process(es), "
                             f"resumed with {self.group.world}")
        try:
            self.model.load_state_dict(state["state_dict"])
            self.model.decoder.goals.copy_(state["goals"].to(self.device))
            self.opt.load_state_dict(state["optimizer"])
            torch.set_rng_state(states[self.group.rank])
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise ValueError(f"--resume: {path} is not a resumable checkpoint of this run "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from exc
        if state["rng_cuda"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["rng_cuda"])
        self.history, self.epoch = list(state["history"]), int(state["epoch"])
        self.step, self.step_in_epoch = int(state["step"]), int(state["step_in_epoch"])
        self.best = float(state["best_mAP"])
        self.sums, self.count = dict(state["epoch_sums"]), int(state["epoch_count"])
        if not self.group.main:                          # the saved sums are all ranks'
            self.sums, self.count = {key: 0.0 for key in self.sums}, 0
        if self.group.main:
            truncate_after(self.out, self.step)
        self.say(f"resumed {path}: epoch {self.epoch}, step {self.step}")
