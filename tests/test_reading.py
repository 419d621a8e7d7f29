"""One reader for every source of settings: the same spec from flags, from a sweep or study TOML and from config.json."""

import dataclasses
import json
from typing import Literal

import pytest

from spider_mjx import cli, models, population, reading, studies, sweep
from spider_mjx.annealing import DEFAULT_ANNEALING
from spider_mjx.annealing import AnnealConfig
from spider_mjx.validation import ValidationConfig


@dataclasses.dataclass(frozen=True)
class Inner:
    depth: int = 1


@dataclasses.dataclass(frozen=True)
class Example:
    count: int = 2
    scale: float = 1.0
    name: str = "a"
    kind: Literal["x", "y"] = "x"
    flag: bool = False
    shape: tuple[int, int] | None = None
    values: float | tuple[float, ...] = 0.5
    inner: Inner = Inner()

    def __post_init__(self):
        if self.count < 0:
            raise ValueError(f"`count` must be >= 0, got {self.count}.")


def test_the_reader_converts_by_annotation_and_keeps_the_base():
    base = Example(name="base")
    read = reading.read(Example, {"scale": 3, "shape": [2, 5], "values": [1, 2.5], "inner": {"depth": 4}}, "t", base)
    assert read == Example(scale=3.0, name="base", shape=(2, 5), values=(1.0, 2.5), inner=Inner(4))
    assert isinstance(read.scale, float)
    assert reading.read(Example, {}, "t") == Example()


@pytest.mark.parametrize("table, says", [
    ({"count": 1.5}, "t key 'count' must be an integer, got 1.5."),
    ({"count": True}, "t key 'count' must be an integer, got True."),
    ({"scale": float("nan")}, "t key 'scale' must be a finite number, got nan."),
    ({"scale": "big"}, "t key 'scale' must be a finite number, got 'big'."),
    ({"kind": "z"}, "t key 'kind' must be one of x, y, got 'z'."),
    ({"flag": 1}, "t key 'flag' must be true or false, got 1."),
    ({"shape": [1, 2, 3]}, "t key 'shape' must be a list of 2, got [1, 2, 3]."),
    ({"values": ["a"]}, "t key 'values' must be a finite number or a list, got ['a']."),
    ({"inner": 3}, "t key 'inner' must be a table, got 3."),
    ({"inner": {"depth": "deep"}}, "t table 'inner' key 'depth' must be an integer, got 'deep'."),
    ({"colour": 1}, "unknown key 'colour' in t; allowed: count, flag, inner, kind, name, scale, shape, values."),
    ({"count": -1}, "t: 'count' must be >= 0, got -1."),
])
def test_each_bad_value_is_one_sentence_naming_the_key(table, says):
    with pytest.raises(ValueError) as err:
        reading.read(Example, table, "t")
    assert str(err.value) == says


def test_a_key_spelled_otherwise_than_its_field_is_named_as_spelled():
    with pytest.raises(ValueError, match=r"^t: 'number' must be >= 0, got -1\.$"):
        reading.read(Example, {"number": -1}, "t", keys={"number": "count"})
    with pytest.raises(ValueError, match="unknown key 'count' in t; allowed: number"):
        reading.read(Example, {"count": 1}, "t", keys={"number": "count"})


SWEEP = """model = "rigid"
chains_per_setting = 6
iterations = 40
seed = 3
controls = "zero-mean"
[annealing]
chunk_size = 10
cooling_factor = 0.9
move_fraction = 0.2
[[settings]]
velocity = 1.0
"""
STUDY = """study = "terrain"
model = "rigid"
chains = 6
iterations = 40
budgets = [20, 40]
seed = 3
controls = "zero-mean"
validate_s = 2.0
validate_chains = 2
[annealing]
chunk_size = 10
cooling_factor = 0.9
move_fraction = 0.2
[[cases]]
terrain = "slope:5"
"""
FLAGS = ["anneal", "--model", "rigid", "--chains", "6", "--iterations", "40", "--seed", "3", "--controls",
         "zero-mean", "--chunk-size", "10", "--cooling-factor", "0.9", "--move-fraction", "0.2"]


def test_flags_a_sweep_and_a_study_give_the_same_run_and_annealer():
    args = cli.parse(FLAGS)
    from_flags = run_spec_of(args)
    swept, studied = sweep.parse(SWEEP), studies.parse(STUDY, backend="mujoco")
    assert swept.run == dataclasses.replace(from_flags, preset=None)
    assert studied.run == dataclasses.replace(from_flags, preset=models.default_preset("rigid"))
    annealing = cli.annealing_config(args)
    assert swept.annealing == annealing and studied.annealing == annealing
    assert studied.validation == ValidationConfig(validate_chains=2, validate_s=2.0, validate_perturbed=False)


def run_spec_of(args) -> population.RunSpec:
    """The RunSpec part of the anneal command's flags."""
    return population.RunSpec(**{f.name: getattr(args, f.name) for f in dataclasses.fields(population.RunSpec)})


def test_a_config_json_gives_back_the_annealer_it_saved(tmp_path):
    pop = sweep.population(sweep.parse(SWEEP.replace('model = "rigid"', 'model = "pointmass"')
                                       .replace('controls = "zero-mean"', 'controls = "table"')))
    saved = json.loads(json.dumps(pop.resolved()))
    again = population.Population.from_resolved(saved)
    assert again.config == pop.config and again.seed == 3 and again.sweep == pop.sweep
    saved["optimizer_config"]["cooling_factor"] = "slow"
    with pytest.raises(ValueError, match="^config.json optimizer_config key 'cooling_factor' must be a finite number "
                                         "or a list, got 'slow'.$"):
        population.Population.from_resolved(saved)
    saved["optimizer_config"]["cooling_factor"] = 0.9
    saved["seed"] = 1.5
    with pytest.raises(ValueError, match="config.json key 'seed' must be an integer"):
        population.Population.from_resolved(saved)


def test_the_default_annealer_of_a_config_is_the_commands():
    read = population.annealing_from_table({}, "sweep config")
    assert read == DEFAULT_ANNEALING == cli.annealing_config(cli.parse(["anneal"]))
    assert set(AnnealConfig.FROM_RUN) <= {f.name for f in dataclasses.fields(AnnealConfig)}
