"""Every notebook starts from ``mgtr_ref.course.setup`` and reads its data through the
package, so that it gives its committed outputs from any working directory."""
import json
import os
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9]*.ipynb"))


def _code_cells(notebook: Path) -> list[str]:
    cells = json.loads(notebook.read_text())["cells"]
    return ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]


def test_setup_pins_threads_and_seeds(capsys):
    from mgtr_ref.course import setup

    before = torch.get_num_threads()
    try:
        a = (setup(seed=3, threads=1).random(), torch.rand(1))
        assert torch.get_num_threads() == 1
        b = (setup(seed=3, threads=1).random(), torch.rand(1))
        assert a == b
        assert capsys.readouterr().out.splitlines()[0] == (
            "course setup: 1 torch threads, seed 3, data_samples found")
    finally:
        torch.set_num_threads(before)


def test_every_notebook_starts_with_setup_and_opens_no_relative_path():
    assert len(NOTEBOOKS) == 15
    for notebook in NOTEBOOKS:
        cells = _code_cells(notebook)
        assert "setup()" in cells[0], f"{notebook.name}: its first code cell does not call setup()"
        for source in cells:
            assert '"../' not in source and "'../" not in source, (
                f"{notebook.name}: a path relative to the working directory: use mgtr_ref.course")


def test_the_course_paths_do_not_depend_on_the_working_directory(tmp_path):
    script = ("from mgtr_ref.course import HANDMADE, RESULTS, TOWN\n"
              "print(HANDMADE.exists(), RESULTS.is_dir(), TOWN.exists())")
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                         text=True, check=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.stdout.split() == ["True", "True", "True"]
