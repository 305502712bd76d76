"""Small helpers shared by notebooks, tests and commands.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import os
import random
import tempfile
import zipfile
import zlib
from contextlib import contextmanager
from glob import escape as glob_escape
from pathlib import Path
from typing import Iterator

import numpy as np
import torch


def seed_everything(seed: int = 0) -> np.random.Generator:
    """Seed Python, NumPy and PyTorch (CPU and CUDA); returns a NumPy generator with ``seed``.

    Together with ``torch.use_deterministic_algorithms`` where a caller needs it, a fixed seed
    gives the same scenes, weights and numbers on the CPU.
    """
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # also seeds every CUDA device
    return np.random.default_rng(seed)


@contextmanager
def atomic_file(path) -> Iterator:
    """Open a temporary file next to ``path`` for binary writing; on success it replaces
    ``path`` in one step, on any error it is removed and an existing ``path`` stays intact.
    The temporary file is hidden (``.<name>.*.part``), which directory readers skip; one left
    by a killed earlier write of the same ``path`` is removed first."""
    path = Path(path)
    for stale in path.parent.glob(f".{glob_escape(path.name)}.*.part"):  # a killed earlier write
        stale.unlink(missing_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


DEFLATE_MAX_RATIO = 1032  # deflate's largest expansion of its compressed bytes


def check_npz_members(path) -> None:
    """Refuse an ``.npz`` whose arrays declare more bytes than the file holds (a crafted or
    truncated header would otherwise ask for any amount of memory) or hold Python objects.
    A compressed member may not claim more than deflate can expand to (1,032 times its
    compressed bytes), so memory stays bounded by the file's size."""
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            if (info.compress_type != zipfile.ZIP_STORED
                    and info.file_size > DEFLATE_MAX_RATIO * info.compress_size + 1024):
                raise ValueError(f"array '{info.filename}' claims {info.file_size:,} bytes "
                                 f"from {info.compress_size:,} compressed")
            with archive.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, dtype = read_header(fh)
                if dtype.hasobject:
                    raise ValueError(f"array '{info.filename}' holds Python objects (pickles "
                                     "are refused)")
                declared = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
                if declared > info.file_size - fh.tell():
                    raise ValueError(f"array '{info.filename}' declares shape {shape} of "
                                     f"{dtype} ({declared:,} bytes) but holds "
                                     f"{info.file_size - fh.tell():,}")


def read_npz(path, error: type[Exception]) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file (no pickles); ``error`` names the file when unreadable:
    missing, empty, truncated, not a zip, or with headers that do not match the data."""
    try:
        check_npz_members(path)
        with np.load(path, allow_pickle=False) as f:
            return {name: f[name] for name in f.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise error(f"{path}: cannot read as .npz: {exc}") from exc


def doc_part(obj, start: str, end: str | None = "Taught in notebook") -> str:
    """The paragraphs of ``obj``'s docstring from the one that begins with ``start`` up to the
    one that begins with ``end`` (not included; ``None``: to the end). Notebooks print the
    documentation they discuss with it, found by its words rather than by its position, so a
    new paragraph cannot silently cut a table off. A ``ValueError`` names a missing paragraph."""
    paragraphs = (obj.__doc__ or "").split("\n\n")
    starts = [i for i, p in enumerate(paragraphs) if p.lstrip().startswith(start)]
    if not starts:
        raise ValueError(f"no paragraph of {getattr(obj, '__name__', obj)}'s docstring "
                         f"begins with {start!r}")
    first = starts[0]
    stop = len(paragraphs)
    if end is not None:
        ends = [i for i in range(first + 1, len(paragraphs))
                if paragraphs[i].lstrip().startswith(end)]
        if not ends:
            raise ValueError(f"no paragraph after {start!r} in {getattr(obj, '__name__', obj)}"
                             f"'s docstring begins with {end!r}")
        stop = ends[0]
    return "\n\n".join(paragraphs[first:stop])
