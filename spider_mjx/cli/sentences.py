"""The command line's words: a parse error of tyro as one sentence, a library sentence with its field names said
as flags, the options a command line typed, and the sentence for a model's former name."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
import sys

import tyro

from spider_mjx import models
from spider_mjx.annealing import AnnealConfig
from spider_mjx.cli.flags import SUBCOMMANDS, Command, SimulatorFlag
from spider_mjx.experiment import RunOptions
from spider_mjx.models.settings import ModelSettings, RigidLevers, RigidMorphology


def renamed_value(argv: list[str]) -> str | None:
    """The sentence for a ``--model`` value that names a model by its former name, if one does."""
    for i, arg in enumerate(argv):
        option, _, value = arg.partition("=")
        if option == "--model":
            value = value or (argv[i + 1] if i + 1 < len(argv) else "")
            if value in models.RENAMED:
                return f"--model {value} is now --model {models.RENAMED[value]} (--backend mjx|mujoco|warp picks its simulator)."
    return None


def parse_error_sentence(box: str, argv: list[str]) -> str:
    """tyro's boxed parse error as one sentence: its first section (and the subcommands, if it lists them), then
    where the help is. The box is drawn with Unicode or ASCII lines, depending on the terminal."""
    lines = [line.strip() for line in box.splitlines() if line.strip()][1:-1]  # inside the top and bottom borders
    sections, current = [], []
    for line in lines:
        text = line.strip("│|").strip()
        if set(text) <= set("─-━= "):  # a rule between sections
            if current:
                sections.append(" ".join(current))
            current = []
        elif not text.startswith("For full helptext") and not re.fullmatch(r"spider-mjx.*--help", text):
            current.append(re.sub(r"\s+", " ", text))
    if current:
        sections.append(" ".join(current))
    said = sections[:1] or ["the command line could not be read"]
    said += [s for s in sections[1:] if s.startswith("Available subcommands")]
    sub = next((a for a in argv if a in SUBCOMMANDS), None)
    where = f"spider-mjx {sub} --help" if sub else "spider-mjx --help"
    sentence = "; ".join(s.rstrip(".:") for s in said)
    return f"{sentence[:1].lower()}{sentence[1:]} (see `{where}`)."


def parse(argv: list[str]) -> Command | str:
    """The command that ``argv`` asks for, or the sentence that says why it cannot be read."""
    if argv and not argv[0].startswith("-") and argv[0] not in SUBCOMMANDS:
        # Before tyro, which answers an unknown command followed by --help with the top-level help and exit 0.
        return f"unknown command {argv[0]!r}; the commands are {', '.join(SUBCOMMANDS)} (see `spider-mjx --help`)."
    box = io.StringIO()
    try:
        with contextlib.redirect_stderr(box):
            # Config dataclasses validate themselves while tyro builds them.
            return tyro.cli(Command, args=argv, prog="spider-mjx", config=(tyro.conf.OmitArgPrefixes,))
    except SystemExit as stop:
        if not stop.code:
            sys.stderr.write(box.getvalue())
            raise
        return parse_error_sentence(box.getvalue(), argv)
    except ValueError as err:
        return str(err)


FLAG_FIELDS = tuple(f.name for spec in (ModelSettings, RigidLevers, RigidMorphology, AnnealConfig, SimulatorFlag)
                    for f in dataclasses.fields(spec) if not dataclasses.is_dataclass(f.default))
"""Settings whose messages start with their field name; the command line says their flag instead."""


def flag(name: str) -> str:
    """The command-line flag of a setting's field name: ``solver_iterations`` -> ``--solver-iterations``."""
    return "--" + name.replace("_", "-")


def as_flags(message: str) -> str:
    """A library sentence in the command line's words: a setting's field name in backticks (```micro_batch```), or
    one that starts the sentence (``step_tails must ...``), or an objective weight (``weight velocity must ...``),
    becomes its flag."""
    message = re.sub(r"`([a-z][a-z0-9_]*)`", lambda m: flag(m.group(1)), message)
    message = re.sub(r"\bweight ([a-z_]+) must", lambda m: flag(f"{m.group(1)}_weight") + " must", message)
    for name in FLAG_FIELDS:
        if re.match(rf"{name}\b(?!-)", message):
            return flag(name) + message[len(name):]
    return message


def typed_options(argv: list[str]) -> list[str]:
    """The ``--options`` of a command line in the order typed, each once (``--name=value`` as ``--name``)."""
    return list(dict.fromkeys(arg.partition("=")[0] for arg in argv if arg.startswith("--")))


RESUMABLE = frozenset({"resume", "coordinator_address", "num_processes", "process_id",
                       *(f.name for f in dataclasses.fields(RunOptions))})
"""The ``anneal`` flags that a resumed run may be given: reporting, checkpoints, processes (none changes what the
chains compute)."""


def settings_given(typed: list[str]) -> list[str]:
    """The typed options (``typed_options``) that would change what a run computes."""
    return [option for option in typed if option.removeprefix("--").removeprefix("no-").replace("-", "_")
            not in RESUMABLE]
