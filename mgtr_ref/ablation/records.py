"""What an ablation folder records about its own making: run names, the wall time of every
step with the git commit that did it, and the commit of the package now (outside git, the
digest of its sources).

``record_timing`` appends to ``OUT/timings.jsonl`` (summed over sessions); ``timing_records``
and ``read_timings`` read it back for the results and the planner. The runner and the results
both use this module, and it uses neither.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path


def run_name(row: str, seed: int) -> str:
    """The folder of one run under ``OUT/runs``."""
    return f"{row}-seed{seed}"


def source_digest(package: Path | None = None) -> str:
    """SHA-256 of the package's Python sources: every ``*.py`` under ``package`` (default this
    ``mgtr_ref``) in path order, each as its relative path and its bytes. Equal digests, equal
    code, wherever the package lies."""
    package = Path(package) if package is not None else Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        digest.update(path.relative_to(package).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def git_commit() -> str:
    """HEAD of the package's git checkout, with ``+uncommitted`` if ``mgtr_ref`` has changes.
    Outside a git checkout (an installed package, a copy), "unknown" with the digest of the
    package's sources (``source_digest``), which names the code as exactly: the same function
    on a checkout of a commit gives the same digest."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                                "mgtr_ref"], capture_output=True, text=True, timeout=10
                               ).stdout.strip()
        return head + ("+uncommitted" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return f"unknown (not a git checkout; mgtr_ref sources sha256:{source_digest()[:16]})"


def record_timing(out: Path, step: str, seconds: float, **extra) -> None:
    """Append one step's wall time, the package's git commit and ``extra`` fields (e.g. the
    threads a run had) to ``out/timings.jsonl``."""
    with open(Path(out) / "timings.jsonl", "a") as fh:
        fh.write(json.dumps({"step": step, "seconds": round(seconds, 1),
                             "git_commit": git_commit(), **extra}) + "\n")


def timing_records(out: Path) -> list[tuple[str, float, str | None, int]]:
    """(step, seconds, git commit, runs side by side) of every step recorded in
    ``out/timings.jsonl``, in order (a torn or malformed line skipped; no file: none). A run
    that shared the cores with others (``--parallel``) records how many ran at once, so its
    share of the machine is ``seconds / parallel``."""
    path, records = Path(out) / "timings.jsonl", []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            record = json.loads(line)
            records.append((str(record["step"]), float(record["seconds"]),
                            record.get("git_commit"), max(1, int(record.get("parallel", 1)))))
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
    return records


def read_timings(out: Path) -> tuple[float, list[str]]:
    """Seconds of every step recorded in ``out/timings.jsonl`` and the git commits that did
    them. Steps that ran side by side (``--parallel``) each count their own wall time, so the
    sum can exceed the elapsed time; the runner records that too (step ``"elapsed"``)."""
    records = timing_records(out)
    commits = list(dict.fromkeys(commit for _, _, commit, _ in records if commit))
    return sum(seconds for step, seconds, _, _ in records if step != "elapsed"), commits


def elapsed_seconds(out: Path) -> float:
    """Wall time of the runner's sessions (steps ``"elapsed"``), over all sessions."""
    return sum(seconds for step, seconds, _, _ in timing_records(out) if step == "elapsed")


def first_scenarios(files, count: int) -> list:
    """The first ``count`` scenarios of ``files``, in order."""
    from mgtr_ref.io import iter_scenarios

    out = []
    for f in files:
        for scenario in iter_scenarios(f):
            if len(out) == count:
                return out
            out.append(scenario)
    return out
