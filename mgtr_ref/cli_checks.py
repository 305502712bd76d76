"""Checks every ``mgtr-ref`` command makes before it works (torch-free, imported by all CLIs).

* ``positive_int``, ``positive_float``: argparse types that refuse 0, negatives and
  non-numbers with a message naming the flag (argparse adds it).
* ``refuse_overwriting_inputs``: an output that is the same file as an input (``--out`` equal to
  ``--data``, a checkpoint, the predictions, a training file, a picture ``predict --png`` would
  write) is refused before anything is written: the input would be destroyed.
* ``check_output_file``: the folder of an output file exists and is writable, and the file is
  not something other than a regular file (a device such as ``/dev/null``, a FIFO), checked
  before the work, so that nothing computed is lost at the end.
* ``check_device``: ``cpu``, ``cuda`` or ``cuda:N`` that exists; anything else is an error.
* ``finite_json``: JSON text without ``NaN`` / ``Infinity`` (not JSON): non-finite numbers
  become ``null``.

Every failure is a ``ValueError`` whose message names the flag and the path, which the command
line prints as one line with exit status 2.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Iterable


def _int_at_least(text: str, low: int, words: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {words}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be {words}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1, "a positive integer")


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0, "an integer >= 0")


def share(text: str) -> float:
    """argparse type: a share from 0 to 1 (NaN and text refused)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number from 0 to 1, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def refuse_overwriting_inputs(outputs: dict[str, str | os.PathLike | None],
                              inputs: dict[str, Iterable[str | os.PathLike] | str | None]) -> None:
    """Raise ``ValueError`` when an output would replace an input (module docstring).

    ``outputs``: flag -> file written (``None`` skipped); ``inputs``: flag -> path(s) read.
    A command that writes files into a folder checks each file it will write."""
    for out_flag, out in outputs.items():
        if out is None:
            continue
        out = Path(out)
        for in_flag, paths in inputs.items():
            if paths is None:
                continue
            for path in [paths] if isinstance(paths, (str, os.PathLike)) else paths:
                path = Path(path)
                if _same(out, path):
                    raise ValueError(f"{out_flag} {out} is the same file as {in_flag} {path}: "
                                     f"writing it would destroy the input")


def check_output_file(flag: str, path) -> None:
    """Before any work: ``path`` can be written (its folder exists and is writable, and it
    is not a folder itself)."""
    path = Path(path)
    folder = path.parent
    if path.is_dir():
        raise ValueError(f"{flag} {path} is a directory; name a file")
    if not folder.is_dir():
        raise ValueError(f"{flag} {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"{flag} {path}: the folder {folder} is not writable")
    from mgtr_ref.io.atomic import writable_target

    try:
        writable_target(path)
    except ValueError:
        raise ValueError(f"{flag} {path} exists and is not a regular file (a device, a FIFO "
                         "or a socket); name a file") from None


def check_output_folder(flag: str, path) -> None:
    """Before any work: ``path`` is a folder, or nothing yet (it is made when written)."""
    if path is not None and Path(path).exists() and not Path(path).is_dir():
        raise ValueError(f"{flag} {path}: exists and is not a folder")


def check_device(device: str) -> str:
    """``cpu``, or a CUDA device that exists here (torch is imported only for CUDA)."""
    if device == "cpu":
        return device
    if device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit()):
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: no CUDA device is available here "
                             "(use --device cpu)")
        index = int(device[5:]) if ":" in device else 0
        if index >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: only {torch.cuda.device_count()} CUDA "
                             "device(s) here")
        return device
    raise ValueError(f"--device {device!r}: expected cpu, cuda or cuda:N")


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def finite_json(value, **kwargs) -> str:
    """``json.dumps`` with non-finite floats as ``null`` (strict JSON; module docstring)."""
    return json.dumps(_finite(value), allow_nan=False, **kwargs)
