"""The run directory: configuration, summary, best controls and histories, written atomically, by one process.

A running (or resuming) process holds the directory's lock (``LOCK_FILE``, an ``flock`` the kernel
releases when the process ends, a crash included); a second run, resume or overwrite of a locked
directory is refused in one sentence, and the lock of a process that died is taken over with one.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import files, optimizers, sharding


def prepare(out: Path, overwrite: bool, report=print) -> Path:
    """Create the run directory and take its lock (``lock``), refusing to reuse a non-empty one unless ``overwrite``
    (process 0 only).

    Every refusal is one sentence naming ``--out``: a path that is a file or lies below one, a
    folder that cannot be created or written, a directory another process holds, a directory that is
    not empty.
    """
    out = Path(out)
    if not sharding.is_writer():
        return out
    if out.exists() and not out.is_dir():
        raise ValueError(f"`out` {out} exists and is not a directory.")
    existed = out.is_dir()
    files.refuse_below_a_file(out, "`out`")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"`out` {out} cannot be created: {err.strerror.lower()}.") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ValueError(f"`out` {out} is not writable.")
    files.probe(out, f"`out` {out}")
    lock(out, report)
    if existed and any(p.name != LOCK_FILE for p in out.iterdir()) and not overwrite:
        release(out)
        raise ValueError(f"run directory {out} already exists and is not empty; pass `overwrite` or choose another `out`.")
    return out


def prepare_collection(out: Path, what: str, config_record: dict, overwrite: bool) -> None:
    """A directory of runs (a study, a repertoire): created with its writability probed, refused in one sentence when
    its ``{what}_config.json`` is another's (unless ``overwrite``, which empties it first), then that file written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"`out` {out} is a file, not a {what} directory.")
    files.check_writable(out / f"{what}.json", "`out`", create_folder=True)
    saved = out / f"{what}_config.json"
    if saved.is_file() and json.loads(saved.read_text()) != config_record and not overwrite:
        raise ValueError(f"{out} holds another {what} (its {saved.name} differs): choose another `out`, or give "
                         "`overwrite` to start it again.")
    if overwrite:
        for child in out.iterdir():
            shutil.rmtree(child) if child.is_dir() else child.unlink()
    files.atomic_write_json(saved, config_record)


# -- reading a run directory back ---------------------------------------------------------------

def inside(path: Path, run_dir: Path) -> Path:
    """``path``, refused in one sentence when it is a link that leads out of ``run_dir`` (a hostile or moved file)."""
    path, run_dir = Path(path), Path(run_dir)
    if path.is_symlink() and run_dir.resolve() not in path.resolve().parents:
        raise ValueError(f"{path} is a link to {path.resolve()}, outside the run directory {run_dir}: refused.")
    return path


def read_json_object(path: Path, run_dir: Path) -> dict:
    """The JSON object (a dict) in ``path`` of ``run_dir``; one sentence when it is not one."""
    try:
        saved = json.loads(inside(path, run_dir).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err.__class__.__name__}: {str(err).rstrip('.')}).") from None
    if not isinstance(saved, dict):
        raise ValueError(f"{path} holds a {type(saved).__name__}, not the object of a spider_mjx run.")
    return saved


def read_npz(path: Path, run_dir: Path, keys: tuple[str, ...]) -> dict:
    """The arrays ``keys`` of the .npz ``path`` of ``run_dir`` (no pickled objects); one sentence when it cannot
    be read or lacks one."""
    try:
        with np.load(inside(path, run_dir), allow_pickle=False) as f:
            missing = [k for k in keys if k not in f.files]
            if missing:
                raise ValueError(f"{path} has no {missing[0]!r} array: it is not a spider_mjx file of its kind.")
            return {k: f[k] for k in f.files}
    except ValueError as err:
        if "pickle" in str(err):
            raise ValueError(f"{path} holds pickled objects, which are never loaded: refused.") from None
        raise
    except (OSError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path} cannot be read ({(str(err) or err.__class__.__name__).rstrip('.')}): it is "
                         "truncated or not an .npz file.") from None


# -- the lock ------------------------------------------------------------------------------------

LOCK_FILE = ".lock"
"""Holds the pid of the process that writes the run directory, locked with flock while it runs."""
_HELD: dict[Path, int] = {}
"""The run directories this process holds, and the open file of each lock."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def lock(out: Path, report=print) -> None:
    """Hold ``out``'s lock until this process ends or ``release``; one sentence if another process holds it.

    A lock file left by a process that ended without releasing it (killed, crashed) is taken over, and
    ``report`` says so. Taking a lock this process holds already does nothing.
    """
    out = Path(out)
    key = out.resolve()
    if not sharding.is_writer() or key in _HELD:
        return
    try:
        fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        raise ValueError(f"`out` {out}: its lock file cannot be made: {(err.strerror or str(err)).lower()}.") from None
    recorded = os.read(fd, 32).decode(errors="replace").strip()
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        holder = f" (pid {recorded})" if recorded else ""
        raise ValueError(f"run directory {out} is in use by another spider-mjx process{holder}: wait for it to end "
                         f"or choose another `out`.") from None
    if recorded.isdigit() and int(recorded) != os.getpid() and not _alive(int(recorded)):
        report(f"{out}: took over the lock of process {recorded}, which ended without releasing it")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _HELD[key] = fd


def release(out: Path) -> None:
    """Give up ``out``'s lock (the lock file stays, empty)."""
    fd = _HELD.pop(Path(out).resolve(), None)
    if fd is not None:
        os.ftruncate(fd, 0)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


# -- checkpoints ---------------------------------------------------------------------------------
# A checkpoint is one .npz holding every leaf of the optimizer's state (PRNG keys as raw key
# data), the optimizer's name, the history rows so far, and a SHA-256 of all of it. The newest is
# checkpoint.npz; the one before it is kept as checkpoint.prev.npz, so a checkpoint that fails its
# checksum (a torn copy, a bad disk) falls back to the previous one. An unreadable newest
# checkpoint is set aside as checkpoint.corrupt.npz when the previous one is used, so that the
# next write cannot rotate it over the good one.

CHECKPOINT = "checkpoint.npz"
PREVIOUS_CHECKPOINT = "checkpoint.prev.npz"
CORRUPT_CHECKPOINT = "checkpoint.corrupt.npz"


def _flatten_state(state) -> dict:
    arrays = {}
    for field, value in state._asdict().items():
        if isinstance(value, dict):
            for k, v in value.items():
                arrays[f"state/{field}/{k}"] = np.asarray(v)
        elif jax.dtypes.issubdtype(value.dtype, jax.dtypes.prng_key):
            arrays[f"state/{field}"] = np.asarray(jax.random.key_data(value))
            arrays[f"keyimpl/{field}"] = np.asarray(str(jax.random.key_impl(value)))
        else:
            arrays[f"state/{field}"] = np.asarray(value)
    return arrays


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_checkpoint(out: Path, state, history: dict, optimizer: str = optimizers.DEFAULT) -> None:
    """Write the state and history atomically, keeping the previous checkpoint beside it (a write the disk refuses,
    WriteFailed, leaves both as they were).

    Every process must call it (the state is gathered from all of them); process 0 writes.
    """
    state = sharding.to_host(state)
    if not sharding.is_writer():
        return
    arrays = _flatten_state(state)
    arrays["optimizer"] = np.asarray(optimizer)
    arrays.update({f"history/{k}": np.asarray(v) for k, v in history.items()})
    arrays["sha256"] = np.asarray(_digest(arrays))
    files.atomic_write_bytes(Path(out) / CHECKPOINT, files.npz_bytes(**arrays), keep_previous=Path(out) / PREVIOUS_CHECKPOINT)


def _read_checkpoint(path: Path):
    arrays = read_npz(path, path.parent, ("sha256", "optimizer"))
    digest = str(arrays.pop("sha256"))
    if digest != _digest(arrays):
        raise ValueError(f"{path} fails its checksum")
    state_type = optimizers.module(str(arrays["optimizer"])).State
    fields = {}
    for name in state_type._fields:
        if f"state/{name}" in arrays:
            value = arrays[f"state/{name}"]
            if f"keyimpl/{name}" in arrays:
                fields[name] = jax.random.wrap_key_data(value, impl=str(arrays[f"keyimpl/{name}"]))
            else:
                fields[name] = jnp.asarray(value)
        else:
            prefix = f"state/{name}/"
            fields[name] = {k[len(prefix):]: jnp.asarray(v) for k, v in arrays.items() if k.startswith(prefix)}
    history = {k[len("history/"):]: v for k, v in arrays.items() if k.startswith("history/")}
    return state_type(**fields), history


def remove_unfinished_writes(out: Path) -> list[str]:
    """Delete the temporary files of writes that a killed process left unfinished (``atomic_write_bytes``'s
    ``.NAME.*.tmp``: the file they were to replace is intact); returns their names."""
    if not sharding.is_writer():
        return []
    left = sorted(Path(out).glob(".*.tmp"))
    for path in left:
        path.unlink(missing_ok=True)
    return [path.name for path in left]


def has_checkpoint(out: Path) -> bool:
    """Whether a run directory holds any checkpoint, readable or not."""
    return any((Path(out) / name).exists() for name in (CHECKPOINT, PREVIOUS_CHECKPOINT))


def _problem(err: Exception) -> str:
    """What is wrong with a checkpoint file, in a few words (not the reader's own advice)."""
    if isinstance(err, ValueError) and "checksum" in str(err):
        return "fails its checksum"
    return "is not a readable checkpoint file"


def load_checkpoint(out: Path, report=None):
    """(state, history, path used) from the newest readable checkpoint of a run directory.

    When the newest is unreadable and the previous one is used, the newest is renamed to
    ``checkpoint.corrupt.npz`` and ``report`` (a callable taking a sentence) is told.
    """
    out = Path(out)
    problems = []
    for name in (CHECKPOINT, PREVIOUS_CHECKPOINT):
        path = out / name
        if not path.exists():
            continue
        try:
            state, history = _read_checkpoint(path)
        except Exception as err:  # a torn or corrupted file: fall back to the previous one
            problems.append((name, _problem(err)))
            continue
        if problems:
            bad, why = problems[0]
            if sharding.is_writer():
                os.replace(out / bad, out / CORRUPT_CHECKPOINT)
            if report is not None:
                report(f"{bad} {why}: kept aside as {CORRUPT_CHECKPOINT}; using {name} instead.")
        return state, history, path
    detail = f" ({'; '.join(f'{name} {why}' for name, why in problems)})" if problems else ""
    raise FileNotFoundError(f"no readable checkpoint in {out}{detail}.")
