"""One host loop for every population optimizer: ``lax.scan`` chunks on the device, the host in between.

The optimizer is a module of the shape that :mod:`spider_mjx.search` describes; :func:`run` drives
its jitted chunks, splits the evaluation over every device (``sharding``), shows progress, hands every chunk's
per-chain summary to a callback, and turns a first Ctrl-C into a stop after the running chunk.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from spider_mjx import sharding


class Result(NamedTuple):
    best_x: Any
    best_energy: Any
    best_aux: dict
    x: Any
    energy: Any
    aux: dict
    evaluations: int
    history: dict  # name -> (chunks, chains) array, one row per lax.scan chunk
    state: Any
    wall_time_s: float


def run(
    method,
    energy_fn: Callable,
    x0,
    *,
    key,
    config,
    chain_params=None,
    state=None,
    callback: Callable[[Any, dict], None] | None = None,
    progress: bool = False,
) -> Result:
    """Run ``method`` for ``config.iterations`` iterations (or what is left of a given state).

    ``callback(state, summary)`` runs on the host after every chunk with the chunk's per-chain
    summary (numpy arrays); ``progress`` shows a tqdm bar. Passing ``state`` resumes from it (its
    buffers are donated to the first chunk, so keep a host copy if it is needed afterwards).
    With several devices each evaluates its own chains and the state stays whole on every device. Ctrl-C stops the run after
    the chunk in flight and its callback, with KeyboardInterrupt (a second Ctrl-C stops at once):
    the chunk's input state is already donated, so the callback's state is the one to save.
    """
    started = time.perf_counter()
    if state is None:
        state = method.init(energy_fn, x0, key=key, config=config, chain_params=chain_params)
    if len(jax.devices()) > 1:
        state, chain_params, energy_fn = on_every_device(state, chain_params, energy_fn)
    chunk = method.make_chunk(energy_fn, config)
    history: dict[str, list] = {}
    done = int(state.iteration)
    bar = None
    if progress:
        bar = tqdm(total=config.iterations, initial=done, unit="it", dynamic_ncols=True)
    with interrupt_after_chunk() as interrupted:
        while done < config.iterations:
            length = min(config.chunk_size, config.iterations - done)
            t = time.perf_counter()
            state, summary = chunk(state, chain_params, length)
            summary = sharding.to_host(jax.block_until_ready(summary))  # a wait that lets Ctrl-C in
            done += length
            for name, value in summary.items():
                history.setdefault(name, []).append(np.asarray(value))
            if bar is not None:
                rate = length * state.energy.shape[0] / max(time.perf_counter() - t, 1e-9)
                bar.set_postfix(best=f"{float(np.min(summary['best_energy'])):.4g}", evals_per_s=f"{rate:.3g}")
                bar.update(length)
            if callback is not None:
                callback(state, summary)
            if interrupted():
                raise KeyboardInterrupt
    if bar is not None:
        bar.close()
    if jax.process_count() > 1:
        state = sharding.to_host(state)
    return Result(best_x=state.best_x, best_energy=state.best_energy, best_aux=state.best_aux, x=state.x,
                  energy=state.energy, aux=state.aux, evaluations=int(jnp.sum(state.evaluations)),
                  history={k: np.stack(v) for k, v in history.items()}, state=state,
                  wall_time_s=time.perf_counter() - started)


def on_every_device(state, chain_params, energy_fn):
    """The state and chain parameters whole on every device, and the evaluation split across them (each device
    evaluates its share of the chains)."""
    mesh = sharding.chain_mesh()
    sharding.check_divisible(state.energy.shape[0], mesh)
    state, chain_params = sharding.replicate((state, chain_params), mesh)
    return state, chain_params, sharding.split_evaluation(energy_fn, mesh)


@contextlib.contextmanager
def interrupt_after_chunk():
    """Within it, a first Ctrl-C only sets the flag it yields (a callable); a second one interrupts at once.

    Outside the main thread, where signal handlers cannot be set, Ctrl-C behaves as usual.
    """
    pressed = []
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return

    def on_interrupt(signum, frame):
        if pressed:
            raise KeyboardInterrupt
        pressed.append(signum)
        # On a line of its own, above a progress bar if one is shown.
        tqdm.write("stopping after the running chunk (press Ctrl-C again to stop at once, losing it)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, on_interrupt)
    try:
        yield lambda: bool(pressed)
    finally:
        signal.signal(signal.SIGINT, previous)


