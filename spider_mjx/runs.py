"""The run directory: configuration, summary, best controls and histories, written atomically."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import optimizers, sharding


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old file or the new one, never a torn one.

    In a multi-process run only process 0 writes; the others return at once.
    """
    if not sharding.is_writer():
        return
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, default=_jsonable) + "\n").encode())


def atomic_write_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def atomic_write_csv(path: Path, rows: list[dict]) -> None:
    """Rows as CSV, with a column for every key of any row (empty where a row lacks it)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for row in rows for k in row)), restval="")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def _jsonable(obj):
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def _refuse_below_a_file(path: Path, flag: str) -> None:
    """One sentence naming ``flag`` if a folder above ``path`` is a file (nothing can be made below it)."""
    blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ValueError(f"{flag} {path} lies below {blocking}, which is a file.")


def check_writable(path: Path, flag: str, create_folder: bool = False) -> None:
    """One sentence naming ``flag`` unless a file can be created at ``path``: its folder exists (or, with
    ``create_folder``, can be made) and is writable."""
    parent = Path(path).parent
    _refuse_below_a_file(Path(path), flag)
    if create_folder and not parent.exists():
        try:
            parent.mkdir(parents=True)
        except OSError as err:
            raise ValueError(f"{flag} {path}: the folder {parent} cannot be created: {err.strerror.lower()}.") from None
    if not parent.is_dir():
        raise ValueError(f"{flag} {path}: the folder {parent} does not exist.")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {path}: the folder {parent} is not writable.")


def prepare(out: Path, overwrite: bool) -> Path:
    """Create the run directory, refusing to reuse a non-empty one unless ``overwrite`` (process 0 only).

    Every refusal is one sentence naming ``--out``: a path that is a file or lies below one, a
    folder that cannot be created or written, a directory that is not empty.
    """
    out = Path(out)
    if not sharding.is_writer():
        return out
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory.")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ValueError(f"run directory {out} already exists and is not empty; pass --overwrite or choose another --out.")
    _refuse_below_a_file(out, "--out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"--out {out} cannot be created: {err.strerror.lower()}.") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out} is not writable.")
    return out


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


def save_checkpoint(out: Path, state, history: dict, optimizer: str = "sa") -> None:
    """Write the state and history atomically, keeping the previous checkpoint beside it.

    Every process must call it (the state is gathered from all of them); process 0 writes.
    """
    state = sharding.to_host(state)
    if not sharding.is_writer():
        return
    arrays = _flatten_state(state)
    arrays["optimizer"] = np.asarray(optimizer)
    arrays.update({f"history/{k}": np.asarray(v) for k, v in history.items()})
    arrays["sha256"] = np.asarray(_digest(arrays))
    latest = Path(out) / CHECKPOINT
    if latest.exists():
        os.replace(latest, Path(out) / PREVIOUS_CHECKPOINT)
    atomic_write_npz(latest, **arrays)


def _read_checkpoint(path: Path):
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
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
