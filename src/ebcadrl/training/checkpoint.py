"""Atomic checkpoints: everything a killed run needs to continue exactly (docs/design.md §5.3, §10)."""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import torch

from ebcadrl.training.faults import fault_point

# mkstemp creates files 0600; the replaced file gets the mode a plain open() would give it
_UMASK = os.umask(0o022)
os.umask(_UMASK)


class OutputError(RuntimeError):
    """A file cannot be written (full disk, read-only or missing location, a file where a folder must
    be); the message is one line naming the file and what to do."""


def _mount_point(path: Path) -> Path:
    """The mount point of the file system that holds ``path`` (or would hold it)."""
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    while not os.path.ismount(path):
        path = path.parent
    return path


def write_error(err: OSError, path: str | Path) -> OutputError:
    """``err``, raised while writing ``path``, as one line that says what went wrong and what to do."""
    path = Path(path)
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        return OutputError(f"no space left on {_mount_point(path)} while writing {path}: free space there "
                           "(the run resumes with resume=true) or write elsewhere")
    if err.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        return OutputError(f"cannot write {path}: its location is read-only or not writable "
                           f"({err.strerror}); choose a writable output location")
    if err.errno in (errno.ENOTDIR, errno.EEXIST):
        blocker = next((p for p in (path, *path.parents) if p.is_file()), path)
        return OutputError(f"cannot write {path}: {blocker} is a file, not a folder; choose another output "
                           "location or move the file")
    if err.errno == errno.ENOENT:
        return OutputError(f"cannot write {path}: its location does not exist and cannot be created "
                           f"({err.strerror}); choose another output location")
    return OutputError(f"cannot write {path}: {err.strerror or err}")


def _replace_atomically(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """``write`` a temporary file in ``path``'s folder, fsync, then rename it over ``path``.

    A reader (or a run killed mid-write) sees either the old file or the new one, never a torn file.
    A failed write (``OutputError``, one line) leaves the old file and no temporary file.
    """
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.chmod(tmp, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            fault_point(f"{path.name}:written")  # the temporary file complete, not yet renamed
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(err, OSError):
            raise write_error(err, path) from err
        raise
    fault_point(f"{path.name}:replaced")
    return path


def save_atomic(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path``, atomically (see ``_replace_atomically``)."""
    return _replace_atomically(path, lambda f: torch.save(obj, f))


def write_text_atomic(text: str, path: str | Path) -> Path:
    """Write ``text`` (UTF-8) to ``path``, atomically (see ``_replace_atomically``)."""
    return _replace_atomically(path, lambda f: f.write(text.encode()))


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be read: corrupt, empty or truncated."""


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint written by ``save_atomic`` with ``weights_only=True`` (tensors and plain data);
    ``CheckpointError`` naming the file when it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises RuntimeError, EOFError, UnpicklingError … for a damaged file
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"cannot read {path} ({path.stat().st_size} bytes): it is corrupt, empty or "
                              f"truncated ({reason})") from err


TEMPORARY_GLOB = ".*.tmp"  # what _replace_atomically names its temporary files


def remove_stale_temporaries(*folders: Path) -> list[Path]:
    """Delete the temporary files a killed ``_replace_atomically`` left in ``folders``; returns them."""
    removed = []
    for folder in folders:
        for path in Path(folder).glob(TEMPORARY_GLOB) if Path(folder).is_dir() else ():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def rng_state() -> dict[str, Any]:
    """The global torch RNG states (CPU and every CUDA device)."""
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what ``rng_state`` returned."""
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
