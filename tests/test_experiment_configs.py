"""Every TOML of experiments/ reads as the command it is written for: a config that no longer parses fails here."""

from pathlib import Path

import pytest

from spider_mjx import repertoire, studies, sweep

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
    if path.name.startswith("repertoire_"):
        config = repertoire.parse(text)
        assert config.cells() and config.conditions
    elif path.name.startswith("study_"):
        # The repertoire arm's directory is built by another command; the committed build of it stands in.
        text = text.replace('repertoire = "runs/repertoire_losses"', f'repertoire = "{LOSS_REPERTOIRE}"')
        config = studies.parse(text)
        assert config.cases
    else:
        assert sweep.parse(text).settings
