"""The index of data/: every entry, the document and section that first read it, and the command that made it.

    python experiments/data_index.py            # writes data/README.md
    python experiments/data_index.py --check    # exit 1 where data/README.md is not what data/ and docs/ give

An entry is a file or folder at the top of data/, or one level down in a folder that groups entries (``GROUPS``).
Its command is a ``spider-mjx ...`` or ``python experiments/...`` command of the documents that names the entry
itself, else the last one of the section of its first mention at or above that mention (said so); an entry no
document reads is listed as such. tests/test_data_index.py runs the check.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
GROUPS = ("optimizers", "repertoire", "reproduce", "steer", "studies", "walk", "rigid_controls_cpu", "search_probes_cpu")
"""Folders of data/ whose entries are listed one by one."""
DOCS = ("README.md", "docs")
COMMAND = re.compile(r"(spider-mjx [^`|]+|python3? experiments/[^`|]+)")
HEADER = """# data/: what each entry is, which command made it, which document reads it

Made by `python experiments/data_index.py` from data/ and the documents (README.md, docs/); `tests/test_data_index.py`
fails when this file is not what they give. The command is one that names the entry, else the one written nearest
above the entry's first mention (its section's: read the section for its sizes and device).

| entry | read by (first mention) | section | command |
|---|---|---|---|
"""


def entries() -> list[str]:
    """Every entry of data/, relative to the repository, sorted."""
    found = []
    for path in sorted(DATA.iterdir()):
        if path.name == "README.md":
            continue
        if path.is_dir() and path.name in GROUPS:
            found += [str(p.relative_to(ROOT)) for p in sorted(path.iterdir())]
        else:
            found.append(str(path.relative_to(ROOT)))
    return found


def documents() -> list[Path]:
    paths = []
    for doc in DOCS:
        path = ROOT / doc
        paths += sorted(path.glob("*.md")) if path.is_dir() else [path]
    return paths


def mentions(entry: str, line: str) -> bool:
    """Whether ``line`` names ``entry`` (with or without its data/ prefix), not a longer name that starts with it."""
    return any(re.search(rf"(?<![\w/]){re.escape(n)}(?![\w.-])", line) for n in (entry, entry.removeprefix("data/")))


def naming_command(entry: str, texts: dict[Path, list[str]]) -> str:
    """A command of the documents that writes ``entry`` (names it after ``--out``), else one that names it, or ''."""
    named = [match.group(1).strip().rstrip(chr(92)).strip() for lines in texts.values() for line in lines
             for match in [COMMAND.search(line)] if match and mentions(entry, match.group(1))]
    writing = [c for c in named if mentions(entry, c.partition("--out")[2])]
    return (writing or named or [""])[0]


def first_mention(entry: str, texts: dict[Path, list[str]]) -> tuple[str, str, str] | None:
    """(document, section, command) of the first mention of ``entry``: the command that names it, else the one
    written nearest above the mention in its section (marked so)."""
    named = naming_command(entry, texts)
    for path, lines in texts.items():
        for number, line in enumerate(lines):
            if mentions(entry, line):
                section, command = "", named
                for above in range(number, -1, -1):
                    if not command:
                        match = COMMAND.search(lines[above])
                        command = f"{match.group(1).strip().rstrip(chr(92)).strip()} (nearest above)" if match else ""
                    if lines[above].startswith("#"):
                        section = lines[above].lstrip("#").strip()
                        break
                shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
                return str(shown), section, command
    return None


def joined_lines(text: str) -> list[str]:
    """The lines of ``text``, a shell line continued with a backslash joined to the next."""
    lines: list[str] = []
    for line in text.splitlines():
        if lines and lines[-1].endswith("\\"):
            lines[-1] = lines[-1][:-1].rstrip() + " " + line.strip()
        else:
            lines.append(line)
    return lines


def index() -> str:
    texts = {path: joined_lines(path.read_text()) for path in documents()}
    rows = []
    for entry in entries():
        mention = first_mention(entry, texts)
        cells = mention if mention else ("(no document reads it)", "", "")
        command, nearest = cells[2].removesuffix(" (nearest above)"), cells[2].endswith(" (nearest above)")
        shown = f"`{command}`" + (" (the section's, nearest above)" if nearest else "") if command else ""
        rows.append(f"| `{entry}` | {cells[0]} | {cells[1].replace('|', '/')} | {shown} |")
    return HEADER + "\n".join(rows) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with data/README.md instead of writing it")
    args = parser.parse_args()
    made = index()
    if args.check:
        same = (DATA / "README.md").is_file() and (DATA / "README.md").read_text() == made
        print("data/README.md is up to date" if same else "data/README.md differs: run python experiments/data_index.py")
        return 0 if same else 1
    (DATA / "README.md").write_text(made)
    print(f"wrote {DATA / 'README.md'} ({len(entries())} entries)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
