"""Files written whole or not at all, and paths checked for writability by writing.

A result is written to a temporary file beside its path, flushed to the disk and renamed over it,
so a reader (or a run that resumes after a crash) sees the old file or the new one, never a torn
one; in a multi-process run only process 0 writes. Whether a path can be written is found by
creating a probe file there and removing it: permissions alone do not tell (a read-only or special
filesystem, root on /sys).
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from spider_mjx import sharding


class WriteFailed(Exception):
    """A result or checkpoint could not be written (no space, an I/O error): the file it was to replace is intact."""

    def __init__(self, path: Path, err: OSError):
        self.path = Path(path)
        super().__init__(f"could not write {path}: {(err.strerror or str(err)).lower()}")


def _written(path: Path, data: bytes) -> str:
    """``data`` in a new temporary file beside ``path`` (flushed to the disk); its name. WriteFailed (naming
    ``path``) where the disk refuses, and no temporary file is left."""
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        return tmp
    except BaseException as err:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise WriteFailed(path, err) from None
        raise


def atomic_write_bytes(path: Path, data: bytes, keep_previous: Path | None = None) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old file or the new one, never a torn one; with
    ``keep_previous``, the old file is moved there once all of ``data`` is on the disk.

    In a multi-process run only process 0 writes; the others return at once. WriteFailed when the disk
    refuses (the old file stays).
    """
    if not sharding.is_writer():
        return
    path = Path(path)
    tmp = _written(path, data)
    try:
        if keep_previous is not None and path.exists():
            os.replace(path, keep_previous)
        os.replace(tmp, path)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise WriteFailed(path, err) from None


def atomic_write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, default=jsonable) + "\n").encode())


def npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()


def atomic_write_npz(path: Path, **arrays) -> None:
    atomic_write_bytes(path, npz_bytes(**arrays))


def atomic_write_csv(path: Path, rows: list[dict]) -> None:
    """Rows as CSV, with a column for every key of any row (empty where a row lacks it)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for row in rows for k in row)), restval="")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def jsonable(obj):
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def refuse_below_a_file(path: Path, what: str) -> None:
    """One sentence naming ``what`` (the setting that gave the path) if a folder above ``path`` is a file (nothing can be made below it)."""
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ValueError(f"{what} {path} lies below {blocking}, which is a file.")


def probe(folder: Path, what: str) -> None:
    """One sentence (``what`` names the path as the user gave it) unless a file can be created in ``folder`` and
    removed again: permissions alone do not tell (a read-only or special filesystem, root on /sys)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".spider-mjx-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(f"{what}: no file can be written in {folder}: {(err.strerror or str(err)).lower()}.") from None


def check_writable(path: Path, what: str, create_folder: bool = False) -> None:
    """One sentence naming ``what`` (the setting that gave the path) unless a file can be created at ``path``: its folder exists (or, with
    ``create_folder``, can be made) and a probe file can be written in it and removed."""
    parent = Path(path).parent
    refuse_below_a_file(Path(path), what)
    if create_folder and not parent.exists():
        try:
            parent.mkdir(parents=True)
        except OSError as err:
            raise ValueError(f"{what} {path}: the folder {parent} cannot be created: {err.strerror.lower()}.") from None
    if not parent.is_dir():
        raise ValueError(f"{what} {path}: the folder {parent} does not exist.")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path}: the folder {parent} is not writable.")
    probe(parent, f"{what} {path}")
