"""Small helpers shared by notebooks, tests and commands.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import os
import random
import threading
import time
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import torch

from mgtr_ref.io.atomic import publish, temporary_beside


def seed_everything(seed: int = 0) -> np.random.Generator:
    """Seed Python, NumPy and PyTorch (CPU and CUDA); returns a NumPy generator with ``seed``.

    Together with ``torch.use_deterministic_algorithms`` where a caller needs it, a fixed seed
    gives the same scenes, weights and numbers on the CPU.
    """
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # also seeds every CUDA device
    return np.random.default_rng(seed)


def exit_with_parent(parent: int) -> None:
    """A worker process's initializer: end the worker as soon as ``parent`` (the process that
    started it) is gone.

    A pool worker holds both ends of the pool's pipes, so it never reads end-of-file from them:
    when its parent is killed (SIGKILL, out of memory) it finishes the job in hand and then
    waits for work forever. A daemon thread watches the parent's pid instead; a process whose
    parent dies gets another parent (POSIX), and the worker then ends at once, writing nothing.
    """
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.25)
        os._exit(1)
    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


@contextmanager
def atomic_file(path) -> Iterator:
    """Open a temporary file next to ``path`` for binary writing; on success it replaces
    ``path`` in one step, on any error (a full disk included) it is removed and an existing
    ``path`` stays intact (``mgtr_ref.io.atomic``: a symlink is written through, any other
    non-regular file there is refused, and a killed writer's temporary file is cleaned up
    without touching one another writer still has open)."""
    fd, tmp, target = temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
        publish(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_figure(fig, path, dpi: int) -> Path:
    """Write a matplotlib figure atomically (``atomic_file``): a failed write (a full disk,
    a device given as the output) leaves an earlier picture intact. The format follows the
    file's extension (PNG without one)."""
    path = Path(path)
    with atomic_file(path) as fh:
        fig.savefig(fh, dpi=dpi, format=path.suffix[1:].lower() or "png")
    return path


SAFE_NAME_CHARACTERS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
                                 "0123456789._-")
MAX_NAME_LENGTH = 100


def safe_file_name(text: str, taken: set[str] | None = None) -> str:
    """A file name made from ``text`` (a scenario id read from a file, which may hold ``/``,
    ``..`` or be an absolute path): letters, digits, ``.``, ``_`` and ``-`` kept, anything
    else replaced by ``_``, no leading dot, at most 100 characters. Where that changed the
    text, or the name is already in ``taken`` (which then receives it), the first 8 hex
    digits of the text's SHA-1 are appended, so different ids never share a file."""
    import hashlib

    name = "".join(c if c in SAFE_NAME_CHARACTERS else "_" for c in text).lstrip(".")
    name = name[:MAX_NAME_LENGTH]
    if name != text or not name or (taken is not None and name in taken):
        name = f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:8]}"
    if taken is not None:
        taken.add(name)
    return name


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
