"""``spider-mjx``: anneal spiders, sweep objective weights, run studies, build repertoires and steer with them, replay
gaits, benchmark evaluators.

A thin layer: it parses flags (``cli.flags``, the library's specs as tyro reads them) and calls
:mod:`spider_mjx.experiment` (``anneal``, ``sweep``), :mod:`spider_mjx.finished` (``replay``), :mod:`spider_mjx.studies`
(``study``), :mod:`spider_mjx.repertoire` (``repertoire``), :mod:`spider_mjx.steering` (``steer``) or
:mod:`spider_mjx.bench`. A problem with what was asked for is one sentence on stderr (``cli.sentences``
says the library's field names as flags) and exit status 2.
"""

from __future__ import annotations

# MuJoCo fixes its OpenGL backend when first imported, which the modules below do.
from spider_mjx.viz import gl
from spider_mjx.annealing import ANNEALERS, SHARED_ANNEALING

gl.use_headless_gl()

import dataclasses  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

from spider_mjx import (bench, experiment, files, finished, function_benchmark, host_loop, objective, optimizers,  # noqa: E402
                        population, repertoire, reproduce, steering, studies, sweep)
from spider_mjx.annealing import AnnealConfig  # noqa: E402
from spider_mjx.cli.flags import (SUBCOMMANDS, Anneal, Bench, Repertoire, Replay, Reproduce, Steer, Study, Sweep,  # noqa: E402
                                  WeightFlags)
from spider_mjx.cli.sentences import (as_flags, flag, parse, renamed_value, settings_given,  # noqa: E402
                                      typed_options)
from spider_mjx.models import settings  # noqa: E402

__all__ = ["SUBCOMMANDS", "WeightFlags", "annealing_config", "as_flags", "main", "parse", "typed_options"]


def anneal(args: Anneal, typed: list[str] = ()) -> dict:
    if args.resume is not None:
        given = settings_given(typed)
        if given:
            raise ValueError(f"{', '.join(given)} cannot be given with --resume: a resumed run keeps the settings of "
                             f"{args.resume / 'config.json'} (only reporting, checkpoint and process flags may change).")
        args.run.join_processes()
        return experiment.resume(args.resume, args.run.options)
    if args.init_from is not None and args.start is not None:
        raise ValueError("--start and --init-from both say where the chains start: give one of them.")
    check_annealer_flags(args, typed)
    args.run.join_processes()
    weights = {term: getattr(args.weights, f"{term}_weight") for term in objective.TERMS}
    weights.update({target: getattr(args.weights, target) for target in objective.TARGETS})
    chains = args.population(weights, annealing_config(args), args.run.simulator.backend)
    if args.init_from is not None:
        chains = finished.warm_start(chains, args.init_from)
    return experiment.run(chains, args.out, args.run.options, args.overwrite)


def check_annealer_flags(args: Anneal, typed: list[str]) -> None:
    """One sentence where --annealer or an annealing flag is given to an optimizer that is not the annealer (they
    would be ignored)."""
    chosen = args.optimizer.optimizer
    if optimizers.module(chosen).Config is AnnealConfig:
        return
    own = [name for name in settings.given(args.annealing) if name not in SHARED_ANNEALING]
    given = (["--annealer"] if "--annealer" in typed else []) + [flag(name) for name in own]
    if given:
        them = "them" if len(given) > 1 else "it"
        raise ValueError(f"{', '.join(given)} {'set' if len(given) > 1 else 'sets'} the annealer's settings, and "
                         f"--optimizer {chosen} is not the annealer: give {them} with --optimizer sa, or leave {them} "
                         "out.")


def run_bench(args: Bench) -> list[dict]:
    levers = args.levers.given()
    if levers and not {"rigid", "warp"} & set(args.groups):
        raise ValueError(f"{flag(next(iter(levers)))} applies to the rigid and warp groups only; --groups is "
                         f"{' '.join(args.groups)}.")
    if args.function_methods != function_benchmark.METHODS and "functions" not in args.groups:
        raise ValueError(f"--function-methods applies to the functions group only; --groups is {' '.join(args.groups)}.")
    return bench.run(args.smoke, args.out, args.groups, levers, args.function_methods)


def run_reproduce(args: Reproduce) -> int:
    """The reproduction's entries (``--entries``: listed only); 130 when a step was stopped, 1 when one failed."""
    if args.entries:
        for entry in reproduce.chosen(reproduce.read_catalogue(args.catalogue), args.only):
            steps = entry.steps(args.scale)
            print(f"{entry.name} ({entry.document}: {entry.section})" + ("" if steps else f": no {args.scale} steps"))
            for step in steps:
                print(f"    {step.run}")
        return 0
    try:
        state = reproduce.run(args.catalogue, args.scale, args.out, args.only, args.overwrite)
    except KeyboardInterrupt as err:
        print(f"spider-mjx: reproduce stopped ({err}): the same command goes on from there.", file=sys.stderr)
        return 130
    print((args.out / reproduce.SUMMARY).read_text())
    failed = [name for name, record in state["entries"].items() if record["status"].startswith("failed")]
    if failed:
        print(f"spider-mjx: error: {', '.join(failed)} failed (their output is in {args.out}): see above.",
              file=sys.stderr)
        return 1
    return 0


def run_sweep(args: Sweep) -> dict:
    args.run.join_processes()
    config = sweep.load(args.config, args.smoke, args.chains_per_setting, args.iterations)
    options = args.run.options
    if args.smoke:
        options = dataclasses.replace(options, validate_s=population.SMOKE.validate_s)
    return experiment.run(sweep.population(config, args.run.simulator.backend), args.out, options, args.overwrite)


def replay(args: Replay) -> dict:
    if args.validate:
        return finished.validate_run(args.run, args.validation)
    return finished.replay(args.run, args.request)


def annealing_config(args: Anneal) -> AnnealConfig:
    """The annealer of ``--annealer`` with the annealing flags given beside it."""
    return dataclasses.replace(ANNEALERS[args.annealer], **settings.given(args.annealing))


PINNED_AUTOTUNING = "--xla_gpu_autotune_level=0"
"""XLA's GPU autotuner times candidate kernels while it compiles and keeps the fastest, a choice that can differ from
one process to the next, and with it the last bits of a run's results; pinned, the same command twice on one GPU
gives the same bits where docs/devices.md measured it, at a few per cent of speed."""


def pin_gpu_autotuning(environ=os.environ) -> None:
    """``PINNED_AUTOTUNING`` added to ``XLA_FLAGS`` unless they set an autotune level themselves (before JAX starts its
    backend, which reads them)."""
    flags = environ.get("XLA_FLAGS", "")
    if "xla_gpu_autotune_level" not in flags:
        environ["XLA_FLAGS"] = f"{flags} {PINNED_AUTOTUNING}".strip()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    pin_gpu_autotuning()
    command = renamed_value(argv) or parse(argv)
    if isinstance(command, str):
        print(f"spider-mjx: error: {as_flags(command)}", file=sys.stderr)
        return 2
    try:
        if isinstance(command, Anneal):
            anneal(command, typed_options(argv))
        elif isinstance(command, Replay):
            replay(command)
        elif isinstance(command, Sweep):
            run_sweep(command)
        elif isinstance(command, Study):
            backend = command.simulator.backend
            config = studies.load(command.config, command.smoke, backend, command.chains, command.iterations)
            studies.run_study(config, command.out, backend, command.progress, command.overwrite)
        elif isinstance(command, Repertoire):
            backend = command.simulator.backend
            config = repertoire.load(command.config, command.smoke, backend, command.chains_per_cell,
                                     command.iterations)
            repertoire.build(config, command.out, backend, command.progress, command.overwrite)
        elif isinstance(command, Steer):
            steering.steer(command.repertoire, command.steering, command.out, command.condition.given(),
                           command.simulator.backend, command.overwrite, command.video)
        elif isinstance(command, Bench):
            run_bench(command)
        elif isinstance(command, Reproduce):
            return run_reproduce(command)
    except host_loop.RunInterrupted as err:
        again = "the same command" if isinstance(command, (Study, Repertoire)) else f"`spider-mjx anneal --resume {err.run_dir}`"
        print(f"spider-mjx: {as_flags(str(err))}: continue with {again}.", file=sys.stderr)
        return 130  # the shell's code for a command stopped by Ctrl-C (128 + SIGINT)
    except files.WriteFailed as err:
        print(f"spider-mjx: error: {err}; the run stopped with its last good checkpoint and results kept: once the "
              f"disk has room, `spider-mjx anneal --resume {err.path.parent}` continues it (a study: the same command).",
              file=sys.stderr)
        return 1
    except (ValueError, FileNotFoundError) as err:
        print(f"spider-mjx: error: {as_flags(str(err))}", file=sys.stderr)
        return 2
    return 0
