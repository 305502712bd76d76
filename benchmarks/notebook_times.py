"""How long each notebook takes to run, and to read: the figures of the course syllabus.

    python benchmarks/notebook_times.py [NOTEBOOK ...]

Executes every notebook of ``notebooks/`` (or those named) in memory, as nbval does, without
writing anything, and prints per notebook: the wall time of a full run on this machine, the
words of its text (markdown) and lines of its code, and a reading time at 120 words and 10
lines of code per minute (a careful first reading of technical text with its output). Run it
alone: another busy process on a 2-core laptop doubles the times.
"""
from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
WORDS_PER_MINUTE, CODE_LINES_PER_MINUTE = 120, 10


def measure(path: Path) -> dict:
    nb = nbformat.read(path, as_version=4)
    words = sum(len(re.findall(r"\w+", c.source)) for c in nb.cells if c.cell_type == "markdown")
    code = sum(len([line for line in c.source.splitlines() if line.strip()])
               for c in nb.cells if c.cell_type == "code")
    start = time.perf_counter()
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    seconds = time.perf_counter() - start
    reading = words / WORDS_PER_MINUTE + code / CODE_LINES_PER_MINUTE
    return {"notebook": path.stem, "run_s": seconds, "words": words, "code_lines": code,
            "reading_min": reading}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="*", type=Path)
    args = parser.parse_args()
    paths = args.notebooks or sorted(NOTEBOOKS.glob("[0-9]*.ipynb"))
    print(f"{'notebook':<34} {'run (s)':>8} {'words':>6} {'code':>5} {'reading (min)':>14}")
    total = 0.0
    for path in paths:
        row = measure(path)
        total += row["run_s"]
        print(f"{row['notebook']:<34} {row['run_s']:8.1f} {row['words']:6d} "
              f"{row['code_lines']:5d} {row['reading_min']:14.0f}", flush=True)
    print(f"{'all':<34} {total:8.1f}")


if __name__ == "__main__":
    main()
