"""A population: everything that defines a run before it starts, and how one is read back from a run directory.

The model, the optimizer and its config, each chain's objective weights and label, and the seed.
``anneal_population`` builds the population of one objective setting (the ``anneal`` command);
``spider_mjx.sweep`` builds one that holds a grid of settings in blocks of chains.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import jax
import numpy as np

from spider_mjx import models, objective, optimizers, reading, runs, search, sharding
from spider_mjx.annealing import DEFAULT_ANNEALING, AnnealConfig
from spider_mjx.controls import Controls, needs_posture, parse as parse_controls
from spider_mjx.evolution import EvolutionConfig
from spider_mjx.models import SpiderModel
from spider_mjx.models.settings import ModelSettings
from spider_mjx.search import SearchConfig

RENAMED_SETTINGS = {"restart_group_size": "group_size"}
"""Optimizer settings of earlier config.json files under their present names."""


@dataclasses.dataclass(frozen=True)
class Smoke:
    """A sweep or a study shrunk to seconds for tests (``smoke``): a few chains, a few iterations in small chunks,
    short rollouts without warm-up, a short validation."""

    chains: int = 4
    """Chains of a study's runs."""
    chains_per_setting: int = 2
    """Chains of each setting of a sweep (it holds many settings)."""
    iterations: int = 4
    chunk_size: int = 2
    duration_s: float = 0.3
    settle_s: float = 0.1
    warmup_s: float = 0.0
    validate_s: float = 0.5

    @property
    def model_settings(self) -> dict:
        return {"duration_s": self.duration_s, "settle_s": self.settle_s, "warmup_s": self.warmup_s}


SMOKE = Smoke()


@dataclasses.dataclass(frozen=True)
class SweepBlocks:
    """A population made of objective settings, each ``chains_per_setting`` consecutive chains."""

    settings: tuple[str, ...]
    chains_per_setting: int


STARTS = ("uniform", "stepping")
"""Where chains can start (``Population.start``)."""


@dataclasses.dataclass
class Population:
    """Everything that defines a run: the model, the optimizer and its config, each chain's objective weights."""

    command: str  # "anneal" or "sweep": what made it
    model: SpiderModel
    config: SearchConfig  # the optimizer's own config class
    chain_weights: np.ndarray  # (chains, len(objective.COLUMNS)): weights, then targets
    chain_labels: list[str]
    seed: int
    optimizer: str = optimizers.DEFAULT
    sweep: SweepBlocks | None = None
    controls: str = "table"
    """What the optimizer searches (``spider_mjx.controls.parse``): the tables, zero-mean tables, a posture and a
    zero-mean table, or fourier:K harmonics per control function."""
    initial: np.ndarray | None = None
    """(chains, dim) searched vectors every chain starts from (a warm start); None: drawn as ``start`` says."""
    init_from: str | None = None
    """The run directory a warm start's ``initial`` vectors come from."""
    start: str = "uniform"
    """Where the chains start without ``initial`` (``STARTS``): uniformly random vectors in the box (the paper's), or
    the searched vectors nearest to random stepping gaits of the model (``stepping_gaits``)."""

    def __post_init__(self):
        """The optimizer's config takes what the run gives it (``search.RunSpace``: the box of the searched vectors,
        the table's shape, the chains of one setting). Controls with a posture column give the model one (its
        ``posture`` setting)."""
        self.model = model_for_controls(self.model, self.controls)
        if self.start not in STARTS:
            raise ValueError(f"`start` must be one of {', '.join(STARTS)}, got {self.start!r}.")
        self.config = self.config.for_run(self.run_space())

    def run_space(self) -> search.RunSpace:
        """What this run gives its optimizer."""
        space = self.search_space
        low, high = space.bounds()
        return search.RunSpace(np.asarray(low), np.asarray(high), space.shape, self.model.legs, space.table_kernels, self.chains,
                               self.chains_per_setting, self.chain_weights, self.controls)

    @property
    def search_space(self) -> Controls:
        """How a searched vector becomes a control table of the model."""
        model = self.model
        return parse_controls(self.controls, model.control_shape, model.control_low, model.control_high,
                              model.posture_limit_rad)

    @property
    def chains(self) -> int:
        return self.chain_weights.shape[0]

    def first_vectors(self, key) -> np.ndarray | jax.Array:
        """(chains, dim) searched vectors the chains start from: ``initial`` where given, else drawn with ``key`` as
        ``start`` says (uniform ones on the device, where they are drawn: a large population's never cross to the
        host)."""
        if self.initial is not None:
            return np.asarray(self.initial, np.float32)
        space = self.search_space
        if self.start == "stepping":
            return space.encode(self.model.stepping_gaits(key, self.chains))
        return space.initial(key, self.chains)

    @property
    def chains_per_setting(self) -> int:
        """Chains of each objective setting (all of them unless it is a sweep)."""
        return self.chains if self.sweep is None else self.sweep.chains_per_setting

    def setting_chains(self) -> list[np.ndarray]:
        """The chain indices of each objective setting, in order (consecutive blocks of ``chains_per_setting``)."""
        n = self.chains_per_setting
        return [np.arange(start, start + n) for start in range(0, self.chains, n)]

    def check(self) -> None:
        """Refuse, in one sentence, chains that do not divide over this process's devices and an optimizer config that
        does not fit them (its groups: ``check_run``), before anything is written or compiled."""
        if jax.device_count() > 1:
            sharding.check_divisible(self.chains, sharding.chain_mesh())
        self.config.check_run(self.run_space())

    def resolved(self) -> dict:
        """The population as the JSON of ``config.json``."""
        saved = {
            "command": self.command, "model": self.model.name, "model_config": dataclasses.asdict(self.model.config),
            "seed": self.seed, "chains": self.chains, "chain_weights": self.chain_weights.tolist(),
            "chain_labels": self.chain_labels, "optimizer": self.optimizer, "controls": self.controls,
            "start": self.start,
            "optimizer_config": {k: (np.asarray(v).tolist() if isinstance(v, (tuple, np.ndarray)) else v)
                                 for k, v in dataclasses.asdict(self.config).items()},
        }
        if self.init_from is not None:
            saved["init_from"] = self.init_from
        if self.sweep is not None:
            saved["sweep"] = {"settings": list(self.sweep.settings), "chains_per_setting": self.sweep.chains_per_setting}
        return saved

    @classmethod
    def from_resolved(cls, saved: dict, where: str = "config.json") -> "Population":
        """The population of a ``config.json`` (run directories of renamed models and settings included); its
        optimizer's config is read by ``reading.read`` like a TOML's ``[annealing]`` table."""
        model = models.load_saved(saved)
        table = reading.convert(dict, saved["optimizer_config"], f"{where} key 'optimizer_config'")
        config_class = optimizers.module(saved["optimizer"]).Config
        config = reading.read(config_class, {RENAMED_SETTINGS.get(k, k): v for k, v in table.items()},
                              f"{where} optimizer_config", base=config_class())
        sweep = saved.get("sweep")
        blocks = reading.read(SweepBlocks, sweep, f"{where} sweep") if sweep else None
        seed = reading.convert(int, saved["seed"], f"{where} key 'seed'")
        return cls(saved["command"], model, config, objective.padded(saved["chain_weights"]),
                   list(saved["chain_labels"]), seed, saved["optimizer"], blocks, saved.get("controls", cls.controls),
                   init_from=saved.get("init_from"), start=saved.get("start", cls.start))


def from_run_dir(run_dir: Path, saved: dict | None = None) -> Population:
    """The population a run directory's config.json describes; one sentence when it cannot be one."""
    path = Path(run_dir) / "config.json"
    saved = runs.read_json_object(path, run_dir) if saved is None else saved
    try:
        population = Population.from_resolved(saved, str(path))
    except KeyError as err:
        raise ValueError(f"{path} has no {err.args[0]!r}: it is not the config.json of a spider_mjx run.") from None
    except (TypeError, AttributeError, IndexError, OverflowError, MemoryError) as err:
        raise ValueError(f"{path} does not describe a run: {err}.".replace("..", ".")) from None
    weights = population.chain_weights
    if not np.all(np.isfinite(weights)) or len(population.chain_labels) != population.chains:
        raise ValueError(f"{path}: its chain weights must be finite numbers, with one label per chain.")
    return population


def model_for_controls(model: SpiderModel, controls: str) -> SpiderModel:
    """``model``, given a posture column (its ``posture`` setting) where ``controls`` searches one; one sentence for a
    model that has none."""
    if not needs_posture(controls) or model.posture_limit_rad is not None:
        return model
    if "posture" not in {f.name for f in dataclasses.fields(model.config)}:
        raise ValueError(f"`controls` posture needs a spider whose motors hold a set-point angle (the rigid spider), "
                         f"not {model.name}.")
    return models.variant(model, posture=True)


def load_model(name: str, backend: str = "auto", **settings) -> SpiderModel:
    """``models.load`` with a simulator choice (``auto``: the model's default; a model without simulators to choose
    from refuses any other in one sentence)."""
    if backend != "auto":
        settings["backend"] = backend
    return models.load(name, **settings)


def resolve_weights(model_name: str, preset: str | None = None, **overrides: float | None) -> objective.Weights:
    """A preset of the model (default: its own) with any of its weights (``objective.TERMS``) replaced where given
    (None keeps the preset's)."""
    presets = models.presets(model_name)
    name = preset or models.default_preset(model_name)
    if name not in presets:
        raise ValueError(f"unknown preset {name!r} for model {model_name}; choose one of: {', '.join(presets)}.")
    return dataclasses.replace(presets[name], **{k: v for k, v in overrides.items() if v is not None})


def optimizer_config(optimizer: str, model: SpiderModel, annealing: AnnealConfig = DEFAULT_ANNEALING,
                     learning_rate: float | None = None, population_size: int = EvolutionConfig.population_size,
                     std_init: float = EvolutionConfig.std_init) -> SearchConfig:
    """The chosen optimizer's config (``optimizers.config``: the annealer's is ``annealing``, the others take its
    budget and chunking; the box comes from the population), refusing in one sentence an optimizer that
    differentiates the energy on a model without gradients. ``learning_rate`` is Adam's (``gradient``, ``openes``;
    None: their own default); ``population_size`` and ``std_init`` are the evolution strategies'."""
    if optimizers.module(optimizer).NEEDS_GRADIENTS and not model.capabilities.differentiable:
        having = [name for name in models.NAMES if models.capabilities(name).differentiable]
        raise ValueError(f"`optimizer` {optimizer} needs gradients through the physics, which only the "
                         f"{' and '.join(having)} model gives: {model.capabilities.missing['gradients']}.")
    return optimizers.config(optimizer, annealing, learning_rate=learning_rate, population_size=population_size,
                             std_init=std_init)


def anneal_population(model: SpiderModel, weights: objective.Weights, chains: int, seed: int = 0,
                      optimizer: str = optimizers.DEFAULT, config: SearchConfig | None = None,
                      controls: str | None = None, start: str | None = None) -> Population:
    """One objective setting for every chain (the ``anneal`` command); ``config`` defaults to the optimizer's
    config from ``optimizer_config``; ``controls`` is what the optimizer searches (``table`` or ``fourier:K``; None:
    the model's ``default_controls``), ``start`` where the chains start (None: the model's ``default_start``)."""
    controls = controls if controls is not None else model.default_controls
    start = start if start is not None else model.default_start
    config = config if config is not None else optimizer_config(optimizer, model)
    return Population("anneal", model, config, objective.weight_matrix(weights, chains), [weights.label()] * chains,
                      seed, optimizer, controls=controls, start=start)


@dataclasses.dataclass(frozen=True)
class OptimizerChoice:
    """Which optimizer searches, and the settings of the evolution strategies and of Adam (the annealer's are an
    ``AnnealConfig``)."""

    optimizer: Literal[optimizers.NAMES] = Population.optimizer
    """Search method: sa (the paper's simulated annealing), the evosax strategies cmaes, sep-cmaes, openes, lm-ma-es and
    cr-fm-nes (the last two linear in the dimension), bipop-cmaes (CMA-ES with BIPOP restarts; full covariance: for
    the rigid spider's 64 values, slow on the point-mass spider's 3,200), gradient (Adam through the physics,
    pointmass only). Each spends one evaluation per chain and iteration."""
    population_size: int = EvolutionConfig.population_size
    """The evolution strategies: chains per strategy (consecutive chains form one strategy; even for openes and
    cr-fm-nes); bipop-cmaes: slots of one BIPOP run, its largest population."""
    std_init: float = EvolutionConfig.std_init
    """The evolution strategies: initial search standard deviation, as a fraction of the control range."""
    learning_rate: float | None = None
    """gradient, openes: Adam's learning rate as a fraction of the control range (default 0.01 and 0.05)."""

    def config(self, model: SpiderModel, annealing: AnnealConfig = DEFAULT_ANNEALING) -> SearchConfig:
        """This optimizer's config for ``model`` (``optimizer_config``)."""
        return optimizer_config(self.optimizer, model, annealing, self.learning_rate, self.population_size,
                                self.std_init)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """What one objective setting's run computes, but for its weights and its annealer's settings: the spider and
    its settings, the optimizer, the chains, what they search and the seed (the ``anneal`` command's flags)."""

    model: Literal[models.NAMES] = "pointmass"
    """Which spider: the point-mass Experiment I or the rigid-body Experiment II."""
    preset: str | None = None
    """The model's named objective weights (``models.presets``; None: its default preset)."""
    optimizer: OptimizerChoice = OptimizerChoice()
    chains: int = 32
    """Independent chains (the population; one batched evaluation of every chain per iteration)."""
    controls: str | None = None
    """What the optimizer searches: the control table's values (table), the table with every function's mean
    removed (zero-mean), a posture angle per motor and a zero-mean table (posture, rigid only), or K Fourier harmonics
    of every control function (fourier:K); default: the model's (docs/results.md)."""
    start: Literal[STARTS] | None = None
    """Where the chains start: uniformly random controls (uniform, the paper's) or random stepping gaits, every leg
    stepping (stepping: the rigid spider's legs with the phase lags of an arthropod gait, the point-mass spider's
    each at its own phase); default: the model's (docs/results.md)."""
    seed: int = 0
    """PRNG seed of the initial controls and of the optimizer."""
    model_settings: ModelSettings = ModelSettings()

    def __post_init__(self):
        if self.chains <= 0:
            raise ValueError("`chains` must be positive.")

    def population(self, weights: dict[str, float | None], annealing: AnnealConfig = DEFAULT_ANNEALING,
                   backend: str = "auto") -> Population:
        """The population this describes, with the preset's weights replaced where ``weights`` gives one (None keeps
        it) and ``annealing`` as the annealer's config; one sentence for a setting that cannot be run."""
        resolved = resolve_weights(self.model, self.preset, **weights)
        model = load_model(self.model, backend, **self.model_settings.given())
        config = self.optimizer.config(model, annealing)
        return anneal_population(model, resolved, self.chains, self.seed, self.optimizer.optimizer, config,
                                 self.controls, self.start)


def annealing_from_table(raw: dict, where: str) -> AnnealConfig:
    """The annealer of a sweep or study config (``raw``, its top-level table): the spiders' default annealer
    (``DEFAULT_ANNEALING``) with the config's ``iterations`` and its ``[annealing]`` table's fields, read by
    ``reading.read`` (all but those a run derives itself, ``AnnealConfig.FROM_RUN``)."""
    keys = [f.name for f in dataclasses.fields(AnnealConfig) if f.name not in AnnealConfig.FROM_RUN + ("iterations",)]
    config = reading.read(AnnealConfig, raw.get("annealing", {}), f"{where} [annealing]", DEFAULT_ANNEALING,
                          dict(zip(keys, keys)))
    if "iterations" not in raw:
        return config
    return reading.read(AnnealConfig, {"iterations": raw["iterations"]}, where, config, {"iterations": "iterations"})


def resized(run: RunSpec, annealing: AnnealConfig, chains: int | None, iterations: int | None,
            chains_flag: str = "chains") -> tuple[RunSpec, AnnealConfig]:
    """A sweep's or study's run and annealer with the command line's ``chains`` (its flag: ``chains_flag``) and
    ``iterations`` in place of the config's (None: the config's); one sentence for a value that is not a positive
    integer."""
    for flag, value in {chains_flag: chains, "iterations": iterations}.items():
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ValueError(f"`{flag}` must be a positive integer, got {value!r}.")
    if chains is not None:
        run = dataclasses.replace(run, chains=chains)
    if iterations is not None:
        annealing = dataclasses.replace(annealing, iterations=iterations)
    return run, annealing


def run_spec_from_table(raw: dict, where: str, base: RunSpec, keys: dict[str, str]) -> RunSpec:
    """The ``RunSpec`` of a sweep or study config's top keys (``keys``: the config's names of its fields) over
    ``base``, read by ``reading.read``; a model under a former name is one sentence naming its present one."""
    if raw.get("model") in models.RENAMED:
        raise ValueError(f"{where} key 'model': {raw['model']!r} is now called {models.RENAMED[raw['model']]!r}.")
    return reading.read(RunSpec, {k: raw[k] for k in keys if k in raw}, where, base, keys)
