"""Every documented experiment as a named entry of a catalogue, run at one scale into one directory, entry by entry.

A catalogue (``experiments/reproduce.toml`` is ours) is a TOML list of ``[[entry]]`` tables::

    [[entry]]
    name = "main-job"                  # what --only names
    document = "docs/results.md"       # where its tables are shown
    section = "The main job"
    needs = []                         # entries whose directories its commands read ({entry:NAME})
    cpu = [{ out = "run", run = "spider-mjx anneal --out {out}", resume = "spider-mjx anneal --resume {out}" }]
    gpu = [{ out = "run", run = "spider-mjx anneal --chains 1024 --out {out}" }]

Each scale's steps are commands of the CLI (``spider-mjx ...``) or of the experiment scripts (``python
experiments/...``) at that scale's size, run one after another, each in its own process, with ``{out}`` (the
step's path inside the entry's directory), ``{dir}`` (the entry's directory) and ``{entry:NAME}`` (another entry's
directory) filled in. ``run(catalogue, scale, out)`` writes ``OUT/ENTRY/OUT_OF_STEP`` for every step and keeps its
state in ``OUT/reproduce.json`` (written atomically after every step): the scale, the code it runs (``CodeVersion``:
the git commit where there is one, and a hash of the package's sources, the experiments' scripts and configs and
the catalogue's steps at that scale, which must match to go on in a directory), and per step its wall time, device and status.

Run again into the same directory, it goes on where it stopped: finished steps are skipped, and a step cut off
mid-way goes on as its ``resume`` says (a run from its last checkpoint, a study or a repertoire by its own command
again, which keeps their finished runs) or starts again. Ctrl-C (or ``timeout --signal=INT``) stops the step in flight at its next checkpoint, so the GPU scale
runs in calls of a few minutes each. After every entry its tables (``result_tables.entry_tables``) go to
``OUT/ENTRY/tables.md`` and the summary of all entries to ``OUT/summary.md``.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax

from spider_mjx import files, reading, result_tables
from spider_mjx.tables import Column, markdown_table

SCALES = ("cpu", "gpu")
STATE = "reproduce.json"
SUMMARY = "summary.md"
INTERRUPTED = (130, -2)
"""Exit statuses of a step stopped by Ctrl-C: the CLI's 130, and a script killed by the SIGINT it did not catch."""


@dataclasses.dataclass(frozen=True)
class Step:
    out: str
    """The step's path inside its entry's directory (a run directory, or a file for a step that writes one)."""
    run: str
    """The command, with ``{out}``, ``{dir}`` and ``{entry:NAME}`` to fill in."""
    resume: str = ""
    """How the step goes on where a call cut it off: a command (filled in as ``run`` is; a run directory's resume,
    used once the directory holds its ``config.json``), ``again`` (the same command, for those that keep what they
    finished: a study, a repertoire), or empty: what it wrote is removed and it starts again."""


@dataclasses.dataclass(frozen=True)
class Entry:
    name: str
    document: str
    section: str
    cpu: tuple[Step, ...] = ()
    gpu: tuple[Step, ...] = ()
    needs: tuple[str, ...] = ()

    def steps(self, scale: str) -> tuple[Step, ...]:
        return self.cpu if scale == "cpu" else self.gpu


@dataclasses.dataclass(frozen=True)
class CodeVersion:
    """What code an output directory holds the results of: the git commit (None outside a git checkout) and a hash
    of the sources that make them (``code_version``: what must match for a reproduction to go on in it)."""

    commit: str | None
    source: str


def read_catalogue(path: Path) -> tuple[Entry, ...]:
    """The entries of a catalogue TOML; one sentence for a file that is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"`catalogue` {path} does not exist (experiments/reproduce.toml is ours: run from the "
                                "repository's root, or give another `catalogue`).")
    raw = reading.read_toml(path.read_text(), f"catalogue {path}")
    reading.check_keys(raw, {"entry"}, f"catalogue {path}")
    listed = raw.get("entry", [])
    if not isinstance(listed, list) or not listed:
        raise ValueError(f"catalogue {path} has no [[entry]] tables.")
    entries = tuple(reading.read(Entry, table, f"catalogue {path} entry {i}") for i, table in enumerate(listed))
    names = [e.name for e in entries]
    for entry in entries:
        if names.count(entry.name) > 1:
            raise ValueError(f"catalogue {path} names the entry {entry.name!r} twice.")
        unknown = [n for n in entry.needs if n not in names[:names.index(entry.name)]]
        if unknown:
            raise ValueError(f"catalogue {path} entry {entry.name!r} needs {unknown[0]!r}, which is not an entry "
                             "before it.")
    return entries


def chosen(entries: tuple[Entry, ...], only: tuple[str, ...]) -> tuple[Entry, ...]:
    """The entries ``only`` names (all when empty), in the catalogue's order; one sentence listing the entries for a
    name that is none of them."""
    names = [e.name for e in entries]
    unknown = [n for n in only if n not in names]
    if unknown:
        raise ValueError(f"`only` names no entry {unknown[0]!r}; the entries are {', '.join(names)}.")
    return tuple(e for e in entries if not only or e.name in only)


def code_version(catalogue: Path, entries: tuple[Entry, ...], scale: str) -> CodeVersion:
    """The code this process runs at ``scale``: its git commit where the package lies in a git checkout, and a hash
    of the package's sources, of the experiment scripts and configs beside the catalogue (which steps run and read)
    and of the catalogue's steps at this scale (so that a change to the other scale's steps keeps this one's
    results)."""
    package = Path(__file__).resolve().parent
    catalogue = Path(catalogue).resolve()
    digest = hashlib.sha256()
    sources = sorted(package.rglob("*.py")) + sorted(package.rglob("*.xml"))
    sources += [p for p in sorted(catalogue.parent.glob("*.py")) + sorted(catalogue.parent.glob("*.toml"))
                if p != catalogue]
    for path in sources:
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    digest.update(repr([(e.name, e.steps(scale)) for e in entries]).encode())
    try:
        commit = subprocess.run(["git", "-C", str(package), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    return CodeVersion(commit, digest.hexdigest()[:16])


def device() -> str:
    """The machine a step runs on, in words: its GPU where jax sees one, else its CPU and core count."""
    gpus = [d for d in jax.devices() if d.platform == "gpu"]
    if gpus:
        return f"{len(gpus)} x {gpus[0].device_kind}" if len(gpus) > 1 else gpus[0].device_kind
    name = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        models = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                  if line.startswith("model name")]
        name = models[0] if models else name
    return f"{name}, {os.cpu_count()} cores"


def open_state(out: Path, scale: str, version: CodeVersion, overwrite: bool) -> dict:
    """The state of ``out``: a new one, or its own when it holds this scale of this code (else one sentence, unless
    ``overwrite``: then a new one, which ``run`` writes in place of what ``out`` holds)."""
    path = out / STATE
    if path.is_file() and not overwrite:
        state = json.loads(path.read_text())
        if state.get("scale") != scale or state.get("source") != version.source:
            held = f"the {state.get('scale')} scale of commit {state.get('commit') or 'unknown'}"
            raise ValueError(f"`out` {out} holds {held} (source {state.get('source')}), not the {scale} scale of "
                             f"commit {version.commit or 'unknown'} (source {version.source}): give another `out`, "
                             "or `overwrite` to start it again.")
        return state
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise ValueError(f"`out` {out} is not empty and holds no reproduction: give another `out`, or `overwrite`.")
    return {"scale": scale, "commit": version.commit, "source": version.source, "entries": {}}


def command_of(step: Step, entry_dir: Path, out: Path, text: str | None = None) -> list[str]:
    """The step's command (or ``text``, another of its commands) as a process's arguments (``spider-mjx`` and
    ``python`` as this interpreter)."""
    text = (step.run if text is None else text).replace("{out}", str(entry_dir / step.out))
    text = text.replace("{dir}", str(entry_dir))
    while "{entry:" in text:
        start = text.index("{entry:")
        end = text.index("}", start)
        text = text[:start] + str(out / text[start + 7:end]) + text[end + 1:]
    words = shlex.split(text)
    if words[0] == "spider-mjx":
        return [sys.executable, "-m", "spider_mjx.cli", *words[1:]]
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    return words


def shown(command: list[str]) -> str:
    """A step's command as it would be typed."""
    cli = command[1:3] == ["-m", "spider_mjx.cli"]
    return shlex.join(["spider-mjx", *command[3:]] if cli else ["python", *command[1:]])


def continued(step: Step, entry_dir: Path, out: Path) -> list[str]:
    """The command that goes on with a step cut off mid-way, whose output exists (``Step.resume``)."""
    target = entry_dir / step.out
    if step.resume == "again":
        return command_of(step, entry_dir, out)
    if step.resume and (target / "config.json").is_file():
        return command_of(step, entry_dir, out, step.resume)
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    return command_of(step, entry_dir, out)


def run(catalogue: Path, scale: str, out: Path, only: tuple[str, ...] = (), overwrite: bool = False,
        report: Callable[[str], None] = print) -> dict:
    """Run the chosen entries' steps at ``scale`` into ``out`` (module docstring); returns the state. Raises
    KeyboardInterrupt when a step was stopped (its state saved: the same call goes on)."""
    if scale not in SCALES:
        raise ValueError(f"`scale` must be one of {', '.join(SCALES)}, got {scale!r}.")
    entries = read_catalogue(catalogue)
    todo = chosen(entries, tuple(only))
    out = Path(out)
    version = code_version(catalogue, entries, scale)
    state = open_state(out, scale, version, overwrite)
    for entry in todo:
        missing = [n for n in entry.needs if state["entries"].get(n, {}).get("status") != "done"
                   and n not in {e.name for e in todo}]
        if missing:
            raise ValueError(f"entry {entry.name!r} reads what entry {missing[0]!r} makes, which {out} does not hold "
                             f"finished: add it to `only`.")
    if overwrite and out.exists():
        shutil.rmtree(out)
    files.check_writable(out / STATE, "`out`", create_folder=True)
    files.atomic_write_json(out / STATE, state)
    machine = device()
    for number, entry in enumerate(todo, 1):
        say = lambda text: report(f"[{number}/{len(todo)}] {entry.name}: {text}")
        try:
            run_entry(entry, scale, out, state, machine, version, say)
        except KeyboardInterrupt:
            write_summary(out, state, entries)
            raise
    write_summary(out, state, entries)
    return state


def run_entry(entry: Entry, scale: str, out: Path, state: dict, machine: str, version: CodeVersion,
              say: Callable[[str], None]) -> None:
    """The entry's steps not done yet, one process each, its record in ``state`` saved after every step; its
    tables once all are done. Raises KeyboardInterrupt when a step was stopped."""
    record = state["entries"].setdefault(entry.name, {"status": "pending", "steps": {}})
    steps = entry.steps(scale)
    if record["status"] == "done" or not steps:
        say("done before" if steps else f"no {scale} steps")
        return
    entry_dir = out / entry.name
    entry_dir.mkdir(parents=True, exist_ok=True)
    for step in steps:
        done = record["steps"].get(step.out, {})
        if done.get("status") == "done":
            continue
        going_on = (entry_dir / step.out).exists()
        command = continued(step, entry_dir, out) if going_on else command_of(step, entry_dir, out)
        say(shown(command))
        started = time.perf_counter()
        code = waited(command)
        status = "done" if code == 0 else ("interrupted" if code in INTERRUPTED else f"failed (exit {code})")
        record["steps"][step.out] = {
            "status": status, "wall_s": time.perf_counter() - started + done.get("wall_s", 0.0), "device": machine,
            "commit": version.commit,
            "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
        record["status"] = status if code else "running"
        files.atomic_write_json(out / STATE, state)
        if code in INTERRUPTED:
            raise KeyboardInterrupt(f"{entry.name} stopped in {step.out}")
        if code:
            return
    record["status"] = "done"
    files.atomic_write_bytes(entry_dir / "tables.md", result_tables.entry_tables(entry_dir, steps).encode())
    files.atomic_write_json(out / STATE, state)


def waited(command: list[str]) -> int:
    """The exit status of ``command`` run to its end: a Ctrl-C reaches the step's process too (one process group),
    which stops at its next checkpoint and exits, so this one waits for it rather than killing it."""
    process = subprocess.Popen(command)
    while True:
        try:
            return process.wait()
        except KeyboardInterrupt:
            continue


SUMMARY_COLUMNS = (Column("entry"), Column("status"), Column("steps"), Column("wall_s", "wall (s)", "{:.0f}"),
                   Column("device"), Column("commit"), Column("document"))


def provenance(record: dict, commit_digits: int = 10) -> dict:
    """Where an entry's steps ran (an entry's record of the state): the steps done, their wall time, devices and
    commits (their first ``commit_digits``), and when the last one finished ("-" for what none of them has)."""
    steps = record["steps"].values()
    return {"done": sum(s["status"] == "done" for s in steps), "wall_s": sum(s["wall_s"] for s in steps),
            "device": ", ".join(sorted({s["device"] for s in steps})) or "-",
            "commit": ", ".join(sorted({(s["commit"] or "unknown")[:commit_digits] for s in steps})) or "-",
            "finished": max((s["finished"] for s in steps), default="-")[:10]}


def summary_rows(state: dict, entries: tuple[Entry, ...]) -> list[dict]:
    """One row per entry of the catalogue: its status, steps done, wall time, devices and commits."""
    rows = []
    for entry in entries:
        record = state["entries"].get(entry.name, {"status": "not run", "steps": {}})
        made = provenance(record)
        rows.append({"entry": entry.name, "status": record["status"],
                     "steps": f"{made['done']}/{len(entry.steps(state['scale']))}", "wall_s": made["wall_s"],
                     "device": made["device"], "commit": made["commit"],
                     "document": f"{entry.document} ({entry.section})"})
    return rows


def write_summary(out: Path, state: dict, entries: tuple[Entry, ...]) -> None:
    """``OUT/summary.md``: the summary table of every entry, and the total wall time."""
    rows = summary_rows(state, entries)
    total = sum(r["wall_s"] for r in rows)
    text = (f"# The reproduction at the {state['scale']} scale\n\nsource {state['source']}, "
            f"{total / 60:.1f} min of steps in all\n\n{markdown_table(rows, SUMMARY_COLUMNS)}\n")
    files.atomic_write_bytes(out / SUMMARY, text.encode())
