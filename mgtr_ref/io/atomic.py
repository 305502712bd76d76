"""Writing a file in one step: a temporary file beside it, renamed over it when complete.

Every writer of the project (``mgtr_ref.utils.atomic_file``, ``TFRecordWriter``) goes through
``temporary_beside`` and ``publish``:

* ``writable_target(path)``: the file a write to ``path`` replaces; a symlink is written
  through (the link stays a link), and anything else that is not a regular file (a device such
  as ``/dev/null``, a FIFO, a socket, a folder) is refused, since renaming a new file over it
  would destroy it.
* ``temporary_beside(path)``: a hidden ``.<name>.<pid>-<random>.part`` in the same folder
  (readers of a folder skip hidden and ``*.part`` files). One left by a writer that was killed
  (its process id no longer runs) is removed first; one whose writer still runs is left alone,
  so several processes writing the same file (a shared sample cache) never remove each
  other's files in progress.
* ``publish(tmp, target)``: gives the file a normal file's mode (``mkstemp`` makes 0600) and
  renames it over the target in one step.

A folder that a whole command writes into (a training run, an ablation) has one writer at a
time: ``locked_folder(folder, what)`` holds an advisory lock on ``folder/.lock`` while the
command runs, and a second writer is refused with a message naming the first. The kernel
releases the lock when the process ends, however it ends, so a killed run never leaves a
folder locked. (Where the platform has no ``fcntl``, Windows, folders are not locked.)

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from glob import escape as glob_escape
from pathlib import Path
from typing import Iterator


def writable_target(path) -> Path:
    """The file that a write to ``path`` replaces (module docstring); ``ValueError`` for a
    non-regular file."""
    path = Path(path)
    target = path.resolve() if path.is_symlink() else path
    if target.exists() and not target.is_file():
        raise ValueError(f"{path}: exists and is not a regular file; refusing to replace it")
    return target


def _writer_gone(part: Path, name: str) -> bool:
    """Whether the process whose id is in ``.<name>.<pid>-*.part`` has ended. A name without
    an id (an earlier version's) or an id in use (possibly reused) counts as still writing."""
    pid = part.name[len(name) + 2:].split("-", 1)[0]
    if not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except OSError:                # it runs, under another user
        return False
    return False


def temporary_beside(path) -> tuple[int, str, Path]:
    """(open file descriptor, temporary path, target) for writing ``path`` (module
    docstring)."""
    target = writable_target(path)
    name = target.name
    for part in target.parent.glob(f".{glob_escape(name)}.*.part"):
        if _writer_gone(part, name):
            part.unlink(missing_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{name}.{os.getpid()}-",
                               suffix=".part")
    return fd, tmp, target


def publish(tmp, target: Path) -> None:
    """Give ``tmp`` a normal file's mode and rename it over ``target`` in one step."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, target)


@contextmanager
def locked_folder(folder, what: str) -> Iterator[Path]:
    """Hold ``folder``'s lock while ``what`` (e.g. ``"mgtr-ref train"``) writes into it; a
    ``ValueError`` if another process holds it (module docstring)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:               # no advisory locks here: nothing to hold
        yield folder
        return
    with open(folder / ".lock", "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "another process"
            raise ValueError(f"{folder}: {holder} is writing into this folder; wait for it to "
                             "finish, or choose another folder") from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"{what} (process {os.getpid()})\n")
        lock.flush()
        yield folder                  # closing the file releases the lock
