"""What the training benchmarks share (``train_speed.py``, ``train_memory.py``,
``train_profile.py``): a preset's model on the sample town's samples, stepped as ``train`` steps it.

``TrainingBench(town, preset, precision)`` holds the preset's config, the town's samples, a
model seeded as every benchmark seeds it (torch seed 0, goals drawn at random), the optimiser
that ``train`` builds (``plain_adamw``: AdamW's loop over parameters, the reference rows') and
``step(batch)``: forward under the precision's autocast, backward, optimiser step.
``batch(rng)`` draws a batch of the preset's size. ``train_determinism()`` is the context
``train`` runs in. Everything imports ``mgtr_ref`` when called, so a ``--baseline`` tree
(``worktree.py``) is measured with its own package, falling back to what it had.
"""
from __future__ import annotations

import contextlib
from contextlib import nullcontext
from pathlib import Path


@contextlib.contextmanager
def _deterministic_algorithms():
    import torch

    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous)


def train_determinism():
    """The context ``train`` of the imported package runs in: ``mgtr_ref.runtime.deterministic``,
    or, for a revision from before it, plain ``torch.use_deterministic_algorithms``."""
    try:
        from mgtr_ref.runtime import deterministic
    except ImportError:
        return _deterministic_algorithms()
    return deterministic()


def train_optimizer(model, config, device: str, plain: bool = False):
    """The optimiser ``train`` of the imported package builds (``mgtr_ref.training.optimizer``),
    or, for a revision from before it or when ``plain``, AdamW's loop over parameters."""
    import torch

    try:
        from mgtr_ref.training import optimizer
    except ImportError:
        plain = True
    if plain:
        return torch.optim.AdamW(model.parameters(), lr=config.train.learning_rate,
                                 weight_decay=config.train.weight_decay)
    return optimizer(model, config.train, device)


class TrainingBench:
    """A preset's model, its optimiser and its training step on the town's samples."""

    def __init__(self, town: Path, preset: str, precision: str, device: str = "cpu",
                 plain_adamw: bool = False):
        import numpy as np
        import torch

        from mgtr_ref.inputs.sample import scene_samples
        from mgtr_ref.io import read_scenarios
        from mgtr_ref.model.mgtr import MGTR, PRESETS

        self.cfg, self.device = PRESETS[preset](), device
        self.samples = [s for scene in read_scenarios(town)
                        for s in scene_samples(scene, self.cfg.inputs)]
        torch.manual_seed(0)
        goals = np.random.default_rng(0).normal(size=(3, self.cfg.decoder.num_goals, 2)) * 20
        self.model = MGTR(self.cfg, goals.astype(np.float32)).to(device).train()
        self.opt = train_optimizer(self.model, self.cfg, device, plain_adamw)
        # torch.autocast directly, not mgtr_ref.runtime.autocast: a --baseline revision may
        # predate mgtr_ref.runtime.
        self.cast = (torch.autocast(device_type=device, dtype=torch.bfloat16)
                     if precision == "bf16" else nullcontext())

    def batch(self, rng):
        """A batch of the preset's size drawn by the numpy generator ``rng`` (a new one each
        step, as training has), on the bench's device."""
        from mgtr_ref.inputs.sample import collate

        pick = rng.choice(len(self.samples), self.cfg.train.batch_size)
        return collate([self.samples[i] for i in pick], self.cfg.inputs).to(self.device)

    def step(self, batch) -> None:
        """One training step: forward under autocast, backward, optimiser step."""
        import torch

        with self.cast:
            loss = self.model.loss(batch)["total"]
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        if self.device == "cuda":
            torch.cuda.synchronize()
