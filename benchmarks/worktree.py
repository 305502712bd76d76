"""Run a benchmark script against the package as it was at an earlier git revision.

``run_at_revision(rev, script, args)`` checks ``rev`` out in a temporary git worktree, runs
``script --package-root TREE ARGS...`` in a subprocess (the script puts ``TREE`` first on
``sys.path``, so it imports that tree's ``mgtr_ref``), removes the worktree and returns the
JSON lines the script printed. The benchmarks use it for their ``--baseline REV`` rows, so that
a speed-up or a memory saving is measured side by side on the same machine in one run.

A script takes part with ``add_revision_arguments(parser, help)`` and, after parsing,
``tree = enter_package_root(args)``: the tree whose package is now imported and whose data
files it should read.
"""
from __future__ import annotations

import argparse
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

