"""The docs' tables made from data: the blocks of README.md and docs/*.md that a reproduction's entries fill.

    spider-mjx reproduce --scale cpu --out runs/reproduce_cpu
    python experiments/tables.py collect runs/reproduce_cpu     # its result files into data/reproduce/cpu/
    python experiments/tables.py docs                           # every block rewritten from data/reproduce/
    python experiments/tables.py docs --check                   # exit 1 where a block is not what the data give

A block is the text between ``<!-- reproduce SCALE ENTRY -->`` and ``<!-- /reproduce -->`` in a document: the
entry's tables (``spider_mjx.result_tables.entry_tables`` of the committed files in data/reproduce/SCALE/ENTRY), its
figures, and under them the command, the commit, the device and the date of the entry's steps
(data/reproduce/SCALE/reproduce.json). ``collect`` copies what the tables and figures read (JSON, CSV, Markdown and
PNG files, none of a run's arrays, checkpoints or recordings) and the reproduction's state.

A data block, ``<!-- data PATH -->`` to ``<!-- /data -->``, holds the table of one committed file of data/ that no
entry makes (a GPU measurement of a script: ``experiments/same_bits.py``'s Markdown, ``experiments/max_chains.py``'s
JSON), made by ``result_tables.step_table`` (less the file's own title) and followed by the file's name; ``docs``
rewrites those too.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

from spider_mjx import reproduce, result_tables

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "reproduce"
CATALOGUE = ROOT / "experiments" / "reproduce.toml"
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(<!-- reproduce (cpu|gpu) ([\w-]+) -->\n)(.*?)(<!-- /reproduce -->)", re.S)
DATA_BLOCK = re.compile(r"(<!-- data ([\w./-]+) -->\n)(.*?)(<!-- /data -->)", re.S)
KEPT = (".json", ".csv", ".md", ".png")
LARGEST_FIGURE_BYTES = 400_000
"""A figure larger than this stays out of data/ (the recording and the videos are not figures of the docs)."""


def collect(out: Path, data: Path = DATA) -> Path:
    """The result files of the reproduction in ``out`` copied into ``data/SCALE`` (what was there removed first)."""
    state = json.loads((out / reproduce.STATE).read_text())
    target = data / state["scale"]
    if target.exists():
        shutil.rmtree(target)
    for path in sorted(out.rglob("*")):
        if path.is_file() and path.suffix in KEPT and "checkpoint" not in path.name:
            if path.suffix == ".png" and path.stat().st_size > LARGEST_FIGURE_BYTES:
                continue
            copy = target / path.relative_to(out)
            copy.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, copy)
    return target


def linked(name: Path | str, document: Path) -> Path:
    """The link from ``document`` (README.md or a page of docs/) to ``name``, a path inside the repository."""
    return Path(".." if document.parent.name == "docs" else ".") / name


def figures(entry_dir: Path, document: Path) -> list[str]:
    """Markdown images of the entry's figures, linked from ``document``."""
    pictures = sorted(p for p in entry_dir.rglob("*.png"))
    return [f"![{p.stem}]({linked(p.relative_to(ROOT), document)})" for p in pictures]


def block(scale: str, name: str, document: Path, entries: dict, states: dict, data: Path = DATA) -> str:
    """The generated text of one block (``scale``, entry ``name``), as it stands in ``document`` (``entries``: the
    catalogue's by name; ``states``: each scale's reproduce.json, None where data/ holds none)."""
    if name not in entries:
        raise ValueError(f"{document.name}: a block names no entry {name!r}; the entries are {', '.join(entries)}.")
    entry, entry_dir = entries[name], data / scale / name
    record = states[scale]["entries"].get(name) if states[scale] else None
    if record is None or record["status"] != "done":
        history = "history.md" if document.parent.name == "docs" else "docs/history.md"
        return (f"Not measured at the {scale} scale with the current code: "
                f"`spider-mjx reproduce --scale {scale} --only {name}` measures it. The last measurement, of "
                f"earlier code, with its data and commit: [history.md]({history}).\n")
    steps = entry.steps(scale)
    text = result_tables.entry_tables(entry_dir, steps, heading="#####")
    shown = figures(entry_dir, document)
    made = reproduce.provenance(record, commit_digits=7)
    commands = "; ".join(f"`{s.run.replace(' --out {out}', '')}`" for s in steps)
    return (text + ("\n" + "\n".join(shown) + "\n" if shown else "")
            + f"\n`spider-mjx reproduce --scale {scale} --only {name}` ({commands}): commit {made['commit']}, "
              f"{made['device']}, {made['finished']}, {made['wall_s'] / 60:.1f} min.\n")


def data_block(name: str, document: Path, root: Path = ROOT) -> str:
    """The generated text of a data block: the table of the file ``name`` (relative to the repository) and a link
    to it from ``document``."""
    path = root / name
    if not name.startswith("data/") or not path.is_file():
        raise ValueError(f"{document.name}: a data block names {name!r}, which is no file of data/.")
    table = result_tables.step_table(path)
    if table.startswith("# "):  # the file's own title: the document has its heading
        table = table.split("\n", 1)[1].lstrip("\n")
    return table + f"\n\nFrom [`{name}`]({linked(name, document)}).\n"


def rewritten(document: Path, data: Path = DATA, root: Path = ROOT) -> str:
    """``document``'s text with every block made from the data."""
    entries = {e.name: e for e in reproduce.read_catalogue(CATALOGUE)}
    states = {scale: json.loads(path.read_text()) if (path := data / scale / reproduce.STATE).is_file() else None
              for scale in reproduce.SCALES}
    text = BLOCK.sub(lambda m: m.group(1) + block(m.group(2), m.group(3), document, entries, states, data)
                                + m.group(5), document.read_text())
    return DATA_BLOCK.sub(lambda m: m.group(1) + data_block(m.group(2), document, root) + m.group(4), text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    gather = commands.add_parser("collect", help="copy a reproduction's result files into data/reproduce/SCALE")
    gather.add_argument("out", type=Path)
    docs = commands.add_parser("docs", help="rewrite the blocks of README.md and docs/ from data/")
    docs.add_argument("--check", action="store_true", help="change nothing; exit 1 where a block is stale")
    args = parser.parse_args(argv)
    if args.command == "collect":
        print(f"copied into {collect(args.out)}")
        return 0
    stale = []
    for document in DOCUMENTS:
        text = rewritten(document)
        if text != document.read_text():
            stale.append(document.relative_to(ROOT))
            if not args.check:
                document.write_text(text)
    print(("stale: " if args.check else "rewrote: ") + (", ".join(map(str, stale)) or "none"))
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
