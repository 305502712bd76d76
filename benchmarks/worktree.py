"""Run a benchmark script against the package as it was at an earlier git revision.

``run_at_revision(rev, script, args)`` checks ``rev`` out in a temporary git worktree, runs
``script --package-root TREE ARGS...`` in a subprocess (the script puts ``TREE`` first on
``sys.path``, so it imports that tree's ``mgtr_ref``), removes the worktree and returns the
JSON lines the script printed. The benchmarks use it for their ``--baseline REV`` rows, so that
a speed-up or a memory saving is measured side by side on the same machine in one run.

A script takes part with ``add_revision_arguments(parser, help)`` and, after parsing,
``tree = enter_package_root(args)``: the tree whose package is now imported and whose data
files it should read. ``train_determinism()`` is the determinism context of that package's
``train``, and ``train_optimizer(model, config, device)`` its optimiser.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def add_revision_arguments(parser, baseline_help: str) -> None:
    """``--baseline REV`` and the two hidden flags ``run_at_revision`` passes to the script."""
    parser.add_argument("--baseline", metavar="REV", help=baseline_help)
    parser.add_argument("--package-root", help=argparse.SUPPRESS)
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)


def enter_package_root(args) -> Path:
    """The repository to measure: ``--package-root`` (a baseline run), put first on
    ``sys.path`` so that its ``mgtr_ref`` is imported, or this checkout."""
    if not args.package_root:
        return ROOT
    sys.path.insert(0, args.package_root)
    return Path(args.package_root)


def run_at_revision(rev: str, script: str, args: list[str]) -> list[dict]:
    """The JSON lines ``script`` prints when run on the package at git revision ``rev``."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree),
                        rev], check=True)
        try:
            cmd = [sys.executable, script, "--package-root", str(tree), "--json", *args]
            out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True).stdout
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(tree)], check=True)
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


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


def train_optimizer(model, config, device: str):
    """The optimiser ``train`` of the imported package builds (``mgtr_ref.training.optimizer``),
    or, for a revision from before it, the plain AdamW it used then."""
    import torch

    try:
        from mgtr_ref.training import optimizer
    except ImportError:
        return torch.optim.AdamW(model.parameters(), lr=config.train.learning_rate,
                                 weight_decay=config.train.weight_decay)
    return optimizer(model, config.train, device)
