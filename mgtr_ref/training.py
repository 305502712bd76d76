"""Training and prediction loops for MGTR: seeded, resumable, CPU-first (uses a GPU if asked).

``train(config, data_files, out_dir)``:

1. **Preprocess** (``prepare``): streams the scenarios of ``data_files`` once, one at a time,
   into the content-keyed ``SampleCache`` (``out_dir/cache`` or ``cache_dir``), in ``workers``
   processes where asked, collecting the endpoints for the intention goals on the way
   (K-means, when no goals are given).
2. **Stream** (``SampleDataset``): a ``torch.utils.data`` dataset of (cache file, row) pairs,
   read through a ``DataLoader`` (``workers`` processes; pinned memory on CUDA). Memory holds
   one pair per sample, not the samples, so it does not grow with the split.
3. **Train**: AdamW with the paper's step schedule; the batches of epoch ``e`` are a
   permutation drawn from ``(seed, e)`` alone (``epoch_batches``). A batch is
   ``batch_size`` *agent samples* (see the deviations table).
4. **Validate** after every epoch on ``val_files`` with the official metrics (averages and
   per type and horizon), keep ``best.pt`` (highest average mAP).
5. **Checkpoint** ``last.pt`` after every epoch and every ``checkpoint_every`` steps: weights,
   optimiser, epoch and step, the torch RNG state and the epoch's running loss sums, so that
   ``resume=True`` continues with bit-identical weights on the CPU (tested, also from a run
   killed mid-epoch). Every checkpoint is written atomically; ``load_checkpoint`` reads one
   with ``torch.load(..., weights_only=True)``.
6. **Log** one JSON line per epoch and per intermediate checkpoint to ``metrics.jsonl``:
   ``kind`` ("epoch" or "train"), ``epoch`` (done), ``step`` (done), ``lr``, ``loss`` (mean
   of each term over the epoch's samples so far), ``samples_per_s`` and, per epoch with
   validation, ``val`` (``minADE`` ... ``SoftmAP`` averages and ``by_type_and_horizon``);
   the same numbers go to TensorBoard event files in ``out_dir/tensorboard``
   (``mgtr_ref.run_log``).

``predict_scenarios`` and ``predict_samples`` run a model and return the
project's ``Predictions``.

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: none in the loop (the schedule is Sec. IV-B's); batches count
agents, not scenes (deviations table).
"""
from __future__ import annotations

import collections
import functools
import json
import math
import shutil
import time
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from mgtr_ref.distributed import Group
from mgtr_ref.inputs.sample import AgentSample, SampleCache, collate, scene_samples
from mgtr_ref.io import iter_scenarios
from mgtr_ref.metrics.config import METRICS
from mgtr_ref.metrics.evaluate import evaluate_predictions
from mgtr_ref.model.intention_goals import compute_goals, endpoints_by_type
from mgtr_ref.model.mgtr import MGTR, MGTRConfig, TrainConfig
from mgtr_ref.predictions import Predictions
from mgtr_ref.run_log import TensorBoardLog
from mgtr_ref.runtime import autocast, deterministic, resolve_precision
from mgtr_ref.utils import atomic_file, seed_everything

RUN_FILES = ("last.pt", "best.pt", "metrics.jsonl")  # what a fresh run replaces
RUN_DIRS = ("tensorboard",)                         # and these folders, with their files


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
                    epochs: int | None = None, extra: dict | None = None) -> None:
    """Weights, config, goals and history, written atomically (weights-only loadable), with
    the epochs done and asked for: ``finished`` says whether the run reached them. ``extra``:
    what a resumed run needs (optimiser, RNG states, step)."""
    epochs = epoch if epochs is None else epochs
    state = {"state_dict": model.state_dict(), "config": model.config.to_dict(),
             "goals": model.decoder.goals.cpu(), "history": history, "epoch": epoch,
             "epochs": epochs, "finished": epoch >= epochs, **(extra or {})}
    with atomic_file(path) as fh:
        torch.save(state, fh)


def load_checkpoint(path, device: str = "cpu") -> MGTR:
    """The model of a checkpoint written by ``train`` (refuses pickled objects);
    ``"pretrained"``: the shipped weights (``mgtr_ref.model.pretrained``)."""
    from mgtr_ref.model.pretrained import checkpoint_path

    path = checkpoint_path(path)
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


class SampleDataset(Dataset):
    """Agent samples read from the ``SampleCache`` on demand: memory holds one (file, row)
    pair per sample, so it does not grow with the samples' size."""

    def __init__(self, entries: list[tuple[str, int]]):
        self.index = [(path, i) for path, count in entries for i in range(count)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, j: int) -> AgentSample:
        return SampleCache.load(*self.index[j])


def prepare(files, cache: SampleCache, progress: bool = False, desc: str = "preprocess",
            limit: int | None = None, keep: bool = False, workers: int = 0,
            also: Sequence[SampleCache] = ()):
    """Stream the scenarios of ``files`` once (the first ``limit`` only, if given), filling
    the cache, in ``workers`` processes (0: in this one). Returns the cache entries in the
    scenarios' order, the 8 s endpoints by type (for the goals) and, with ``keep``, the
    ``Scenario`` objects (validation needs their ground truth), else []. ``also``: more
    caches (other inputs, e.g. the Table III rows) filled in the same pass, each scene read
    once and its map and LiDAR work shared (``scene_samples``)."""
    caches = [cache, *also]
    entries: list[tuple[str, int]] = []
    kept: list = []
    pool = _CachePool(caches, workers) if workers else None

    def scenes():
        count = 0
        for f in files:
            for scenario in iter_scenarios(f):
                if limit is not None and count >= limit:
                    return
                count += 1
                if pool is None:
                    entries.append(_fill(caches, scenario))
                else:
                    entries.extend(pool.submit(scenario))
                if keep:
                    kept.append(scenario)
                yield scenario

    bar = tqdm(scenes(), desc=desc, unit="scene", disable=not progress, leave=False)
    try:
        endpoints = endpoints_by_type(bar)
        if pool is not None:
            entries.extend(pool.drain())
    finally:
        if pool is not None:
            pool.close()
    return entries, endpoints, kept


def _fill(caches: list[SampleCache], scenario) -> tuple[str, int]:
    """Fill every cache with ``scenario``'s samples; returns the first cache's entry."""
    shared: dict = {}                       # the scene's map, LiDAR and agent polylines
    return [cache.entry(scenario, shared) for cache in caches][0]


class _CachePool:
    """Worker processes that fill ``SampleCache``s, with at most two scenes per worker in
    flight (memory holds a few scenes, not the split) and results in submission order."""

    def __init__(self, caches: list[SampleCache], workers: int):
        import multiprocessing

        # spawn: a fresh interpreter per worker (forking a process that already runs torch's
        # thread pools can deadlock); each loads the LiDAR extractor once.
        context = multiprocessing.get_context("spawn")
        self.pool = context.Pool(workers, initializer=_cache_worker_start,
                                 initargs=([(c.directory.parent, c.config) for c in caches],))
        self.pending: collections.deque = collections.deque()
        self.window = 2 * workers

    def submit(self, scenario) -> list[tuple[str, int]]:
        """Queue ``scenario``; returns the entries finished meanwhile (in order)."""
        self.pending.append(self.pool.apply_async(_cache_worker_entry, (scenario,)))
        done = []
        while len(self.pending) >= self.window:
            done.append(self.pending.popleft().get())
        return done

    def drain(self) -> list[tuple[str, int]]:
        done = [result.get() for result in self.pending]
        self.pending.clear()
        return done

    def close(self) -> None:
        self.pool.terminate()
        self.pool.join()


_WORKER_CACHES: list[SampleCache] = []      # per preprocessing worker process


def _cache_worker_start(roots_and_configs) -> None:
    torch.set_num_threads(1)                  # the workers share the cores
    _WORKER_CACHES[:] = [SampleCache(root, config) for root, config in roots_and_configs]


def _cache_worker_entry(scenario) -> tuple[str, int]:
    return _fill(_WORKER_CACHES, scenario)


def _goals_from(config: MGTRConfig, endpoints, say=tqdm.write) -> np.ndarray:
    """K-means goals of the training endpoints; ``say`` tells what was filled in."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        goals = compute_goals(endpoints, config.decoder.num_goals, config.train.seed)
    for w in caught:
        say(f"goals: {w.message}")
    return goals


def epoch_batches(config: MGTRConfig, n: int, epoch: int) -> list[np.ndarray]:
    """The sample indices of every batch of ``epoch``: a permutation drawn from the seed and
    the epoch alone, so that a resumed run sees the same order without saved sampler state."""
    order = np.random.default_rng([config.train.seed, epoch]).permutation(n)
    size = config.train.batch_size
    return [order[i: i + size] for i in range(0, n, size)]


def train(config: MGTRConfig, data_files, out_dir, goals: np.ndarray | None = None,
          device: str = "cpu", epochs: int | None = None, progress: bool = True,
          precision: str = "fp32", val_files=None, val_scenes: int | None = None,
          resume: bool = False, checkpoint_every: int | None = None,
          cache_dir=None, workers: int = 0, scenes: int | None = None) -> MGTR:
    """Train MGTR on the scenarios of ``data_files`` (module docstring); returns the model.

    ``precision``: "fp32", "bf16" or "auto" (``mgtr_ref.runtime``); the choice is printed.
    ``val_files``: scored with the official metrics after every epoch (the first
    ``val_scenes``); ``best.pt`` keeps the epoch of the highest average mAP. ``resume``:
    continue from ``out_dir/last.pt`` (bit-exact on CPU). ``checkpoint_every``: also write
    ``last.pt`` every that many steps. ``cache_dir``: the sample cache (default
    ``out_dir/cache``; content-keyed, so runs may share one). ``workers``: DataLoader workers.
    ``scenes``: train on the first that many scenes of ``data_files`` only.
    Runs in ``mgtr_ref.runtime.deterministic()``: the CPU kernels that accumulate
    gradients through indices (the kNN gathers) otherwise add in a thread-dependent order,
    and two runs with one seed drift apart by about 1e-4 within two epochs."""
    with deterministic():
        return _Run(config, data_files, out_dir, goals, device, epochs, progress, precision,
                    val_files, val_scenes, resume, checkpoint_every, cache_dir,
                    workers, scenes).run()


def optimizer(model: torch.nn.Module, train: TrainConfig, device) -> torch.optim.AdamW:
    """AdamW of Sec. IV-B. On CPU and CUDA torch's fused kernel, the same update as the loop
    over parameters (equal to 1e-10 per step) in one call instead of about ten small ones per
    parameter tensor: 3.4 vs 10.7 ms a step for the ``small`` model on 2 cores, 5.9 vs 19.8
    for ``laptop``."""
    fused = torch.device(device).type in ("cpu", "cuda")
    return torch.optim.AdamW(model.parameters(), lr=train.learning_rate,
                             weight_decay=train.weight_decay, fused=fused)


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
                 workers, scenes=None):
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
        cache = SampleCache(Path(cache_dir) if cache_dir else self.out / "cache",
                            config.inputs)
        if not self.group.main:
            self.group.barrier()                         # rank 0 fills the cache first
        endpoints = self._prepare(cache, data_files, val_files, val_scenes, workers, scenes)
        if self.group.main:
            self.group.barrier()
        # Seeded after preprocessing: a cold cache (which loads the LiDAR extractor and so
        # draws from torch's generator) and a warm one give the same weights.
        seed_everything(config.train.seed)
        goals = (_goals_from(config, endpoints, self.say if self.group.world > 1 else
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

    def _prepare(self, cache, data_files, val_files, val_scenes, workers, scenes):
        """The training dataset and the validation samples and scenes (``self.data``,
        ``self.val``); returns the training endpoints for the goals."""
        entries, endpoints, _ = prepare(data_files, cache, self.progress, limit=scenes,
                                        workers=workers)
        if scenes is not None and len(entries) < scenes:
            raise ValueError(f"{', '.join(map(str, data_files))}: {len(entries)} scene(s), "
                             f"fewer than the {scenes} asked for")
        self.data = SampleDataset(entries)
        if not len(self.data):
            raise ValueError(f"{', '.join(map(str, data_files))}: no agents to predict")
        self.say(f"data: {len(entries)} scene(s), {len(self.data)} agent(s) to predict")
        self.val = None
        if val_files:
            val_entries, _, val_scenarios = prepare(val_files, cache, self.progress,
                                                    "validation", val_scenes, keep=True,
                                                    workers=workers)
            val_data = SampleDataset(val_entries)      # read once: --val-scenes bounds it
            self.val = ([val_data[j] for j in range(len(val_data))], val_scenarios)
            self.say(f"validation: {len(val_scenarios)} scene(s), {len(self.val[0])} agent(s)")
        return endpoints

    def say(self, line: str) -> None:
        if self.progress:
            tqdm.write(line)

    def run(self) -> MGTR:
        try:
            return self._epochs()
        finally:
            if self.board is not None:
                self.board.close()

    def _epochs(self) -> MGTR:
        cfg = self.config
        collate_fn = functools.partial(collate, config=cfg.inputs)
        while self.epoch < self.epochs:
            for group in self.opt.param_groups:
                group["lr"] = learning_rate(cfg, self.epoch)
            batches = [b for b in epoch_batches(cfg, len(self.data), self.epoch)
                       if len(b) >= self.group.world]   # each process needs a sample
            weights = [self.group.local_weight(b) for b in batches]
            loader = DataLoader(self.data, batch_sampler=[self.group.shard(b) for b in
                                                          batches[self.step_in_epoch:]],
                                collate_fn=collate_fn, num_workers=self.workers,
                                pin_memory=torch.device(self.device).type == "cuda")
            self.model.train()
            bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{self.epochs}",
                       disable=not self.progress, leave=False, initial=self.step_in_epoch,
                       total=len(batches))
            start, done = time.perf_counter(), self.count   # sums and count: of this epoch
            for batch in bar:
                terms = self._step(batch.to(self.device, non_blocking=True),
                                   weights[self.step_in_epoch])
                n = len(batch.scenario_id)
                for key, value in terms.items():
                    self.sums[key] = self.sums.get(key, 0.0) + value * n
                self.count += n
                self.step_in_epoch += 1
                self.step += 1
                rate = (self.count - done) * self.group.world / (time.perf_counter() - start)
                bar.set_postfix(loss=f"{terms['total']:.1f}", samples_per_s=f"{rate:.1f}")
                if (self.checkpoint_every and self.step % self.checkpoint_every == 0
                        and self.step_in_epoch < len(batches)):
                    self._log({"kind": "train", **self._train_record(rate)})
                    self._save(self.out / "last.pt")
            record = self._train_record((self.count - done) * self.group.world
                                        / (time.perf_counter() - start))
            self.epoch, self.step_in_epoch, self.sums, self.count = self.epoch + 1, 0, {}, 0
            record["epoch"] = self.epoch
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
        self.model.history = self.history
        return self.model.eval()

    def _step(self, batch, weight: float = 1.0) -> dict[str, float]:
        """One optimiser step; ``weight``: this process's share of the batch
        (``mgtr_ref.distributed``; 1 in a single process)."""
        with autocast(self.chosen, self.device):
            loss = self.loss_of(batch)
        self.opt.zero_grad()
        (loss["total"] * weight if weight != 1.0 else loss["total"]).backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.train.grad_clip)
        self.opt.step()
        return {key: float(value.detach()) for key, value in loss.items()}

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

    def _log(self, record: dict) -> None:
        """One record to metrics.jsonl and to TensorBoard (``mgtr_ref.run_log``), by rank 0."""
        if not self.group.main:
            return
        with open(self.out / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps(record, allow_nan=False, default=_json_number) + "\n")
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
        if not path.exists():
            raise ValueError(f"--resume: {path} does not exist (nothing to resume)")
        try:
            state = torch.load(path, map_location=self.device, weights_only=True)
            self.model.load_state_dict(state["state_dict"])
            self.model.decoder.goals.copy_(state["goals"].to(self.device))
            self.opt.load_state_dict(state["optimizer"])
            states = state.get("rng_torch_ranks", [state["rng_torch"]])
            if len(states) != self.group.world:
                raise ValueError(f"written by {len(states)} process(es), resumed with "
                                 f"{self.group.world}")
            torch.set_rng_state(states[self.group.rank])
            if state["rng_cuda"] and torch.cuda.is_available():
                torch.cuda.set_rng_state_all(state["rng_cuda"])
        except (KeyError, RuntimeError, ValueError, OSError) as exc:
            raise ValueError(f"--resume: {path} is not a resumable checkpoint of this run "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from exc
        if MGTRConfig.from_dict(state["config"]) != self.config:
            raise ValueError(f"--resume: {path} was trained with another configuration")
        self.history, self.epoch = list(state["history"]), int(state["epoch"])
        self.step, self.step_in_epoch = int(state["step"]), int(state["step_in_epoch"])
        self.best = float(state["best_mAP"])
        self.sums, self.count = dict(state["epoch_sums"]), int(state["epoch_count"])
        if not self.group.main:                          # the saved sums are all ranks'
            self.sums, self.count = {key: 0.0 for key in self.sums}, 0
        if self.group.main:
            self._truncate_log()
        self.say(f"resumed {path}: epoch {self.epoch}, step {self.step}")

    def _truncate_log(self) -> None:
        """Drop log lines written after the checkpoint (a run killed between the two) and a
        line torn by a kill."""
        log = self.out / "metrics.jsonl"
        if not log.exists():
            return
        kept = [line for line in log.read_text().splitlines()
                if _parsed_step(line) is not None and _parsed_step(line) <= self.step]
        with atomic_file(log) as fh:
            fh.write("".join(f"{line}\n" for line in kept).encode())


def _parsed_step(line: str) -> int | None:
    try:
        return int(json.loads(line)["step"])
    except (ValueError, KeyError, TypeError):
        return None


def _json_number(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def predict_samples(model: MGTR, samples, batch_size: int = 16,
                    precision: str = "fp32") -> Predictions | None:
    """``predict_scenarios`` on samples already made (for instance from the cache); None
    for no samples."""
    cfg = model.config.inputs
    device = next(model.parameters()).device
    chosen = resolve_precision(precision, device)
    was_training = model.training
    model.eval()
    with autocast(chosen, device):
        parts = [model.predict(collate(samples[i: i + batch_size], cfg).to(device))
                 for i in range(0, len(samples), batch_size)]    # none for no samples
    model.train(was_training)
    return concatenate_predictions(parts)


def concatenate_predictions(parts: list[Predictions | None]) -> Predictions | None:
    """The rows of ``parts`` in order (``None`` parts, and an all-``None`` list, skipped)."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return None
    return Predictions(np.concatenate([p.scenario_id for p in parts]),
                       np.concatenate([p.track_id for p in parts]),
                       np.concatenate([p.trajectory for p in parts]),
                       np.concatenate([p.score for p in parts]),
                       track_index=np.concatenate([p.track_index for p in parts]))


def predict_scenarios(model: MGTR, scenarios, batch_size: int = 16,
                      precision: str = "fp32") -> Predictions:
    """6 world-frame trajectories per agent to predict of every scenario, with probabilities
    (``precision`` as in ``train``)."""
    cfg = model.config.inputs
    samples = [s for scenario in scenarios for s in scene_samples(scenario, cfg)]
    return predict_samples(model, samples, batch_size, precision)
