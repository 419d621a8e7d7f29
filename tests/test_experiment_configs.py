"""Every TOML of experiments/ reads as the command it is written for: a config that no longer parses fails here."""

from pathlib import Path

import pytest

from spider_mjx import cli, repertoire, reproduce, studies, sweep

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "experiments").glob("*.toml"))
LOSS_REPERTOIRE = ROOT / "data" / "repertoire" / "pointmass_losses_cpu"
"""The committed build of experiments/repertoire_losses_pointmass.toml, which a study's repertoire arm reads."""


def test_there_are_configs_of_every_kind():
    kinds = {path.name.split("_")[0] for path in CONFIGS}
    assert {"repertoire", "study", "exp1", "exp2", "walk"} <= kinds, kinds


@pytest.mark.parametrize("path", CONFIGS, ids=lambda path: path.name)
def test_every_experiment_config_reads(path):
    text = path.read_text()
    if path.name == "reproduce.toml":
        check_catalogue(path)
    elif path.name.startswith("repertoire_"):
        config = repertoire.parse(text)
        assert config.cells() and config.conditions
    elif path.name.startswith("study_"):
        # The repertoire arm's directory is built by another command; the committed build of it stands in.
        text = text.replace('repertoire = "runs/repertoire_losses"', f'repertoire = "{LOSS_REPERTOIRE}"')
        config = studies.parse(text)
        assert config.cases
    else:
        assert sweep.parse(text).settings


def check_catalogue(path: Path) -> None:
    """Every step of the reproduction's catalogue is a command the CLI parses, or a script of experiments/."""
    entries = reproduce.read_catalogue(path)
    assert {"main-job", "experiment-1", "experiment-2", "paper-findings", "repertoire"} <= {e.name for e in entries}
    for entry in entries:
        assert entry.cpu, entry.name  # every entry has a CPU scale
        assert (ROOT / entry.document).is_file() and entry.section, entry.name
        for step in entry.cpu + entry.gpu:
            words = reproduce.command_of(step, Path("/tmp/entry"), Path("/tmp/out"))
            if words[1:3] == ["-m", "spider_mjx.cli"]:
                parsed = cli.parse(words[3:])
                assert not isinstance(parsed, str), f"{entry.name}: {step.run}: {parsed}"
            else:
                assert (ROOT / words[1]).is_file(), f"{entry.name}: {step.run}"
