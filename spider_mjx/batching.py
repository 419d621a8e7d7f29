"""Evaluating a population in device-sized pieces: memory per evaluation, automatic micro-batches, slices.

Nothing here knows a model: the functions take a batched ``terms_fn`` ((B, *control_shape) ->
dict of (B,) arrays) and the shape of one control table.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from spider_mjx import sharding


def auto_micro_batch(terms_fn: Callable, control_shape: tuple[int, ...], population: int,
                     memory_fraction: float = 0.5) -> int | None:
    """A micro-batch that keeps one device's evaluation within ``memory_fraction`` of its memory.

    Each device evaluates its own ``population / devices`` chains (``sharding.split_evaluation``); the
    micro-batch is the candidates one device simulates at once, a divisor of its share. None when the
    share fits, or on a CPU (no device memory limit is reported). The per-candidate memory comes from
    XLA's memory analysis of ``terms_fn`` at a probe batch.
    """
    local = jax.local_devices()[0]
    stats = local.memory_stats() if hasattr(local, "memory_stats") else None
    if not stats or "bytes_limit" not in stats:
        return None
    share = sharding.device_share(population)
    probe = min(share, 256)
    per_candidate = evaluation_bytes(terms_fn, control_shape, probe) / probe
    fits = int(memory_fraction * stats["bytes_limit"] / max(per_candidate, 1.0))
    if share <= fits:
        return None
    return max(d for d in range(1, share + 1) if share % d == 0 and d <= max(fits, 1))


def evaluation_bytes(terms_fn: Callable, control_shape: tuple[int, ...], batch: int) -> int:
    """Device memory of one call of ``terms_fn`` on ``batch`` float32 tables of ``control_shape`` (arguments,
    temporaries, outputs), by XLA's memory analysis."""
    shape = jax.ShapeDtypeStruct((batch,) + tuple(control_shape), jnp.float32)
    analysis = jax.jit(terms_fn).lower(shape).compile().memory_analysis()
    return analysis.temp_size_in_bytes + analysis.output_size_in_bytes + analysis.argument_size_in_bytes


def in_slices(terms_fn, tables, largest: int, loop_always: bool = False) -> dict:
    """``terms_fn`` over a batch of tables, at most ``largest`` candidates at a time (``lax.map``).

    A batch of at most ``largest`` is one call of ``terms_fn``, unless ``loop_always``: then it too runs in the loop
    (of one slice), so that every batch, whatever its size, is simulated by the same program of ``largest``
    candidates (MJX's last bits depend on that program: docs/devices.md).

    The batch is split into the fewest equal slices of at most ``largest``; where it does not
    divide, the last slice is filled up with copies of the last table, whose results are dropped.
    Strided slices (candidates s, s + n, s + 2n, ...) keep every slice spread over all devices when
    the batch is sharded in contiguous blocks. Each slice is cut inside the loop: the slices stacked
    beforehand, or the batch padded, would be a copy of all the tables, which for the largest
    populations does not fit beside the evaluation (docs/performance.md).
    """
    batch = tables.shape[0]
    n = -(-batch // largest)
    if n == 1 and not loop_always:
        return terms_fn(tables)
    size = -(-batch // n)
    if n * size == batch:
        strided = tables.reshape((size, n) + tables.shape[1:])  # candidate s + n k at [k, s]; no copy
        cut = lambda s: jax.lax.dynamic_index_in_dim(strided, s, axis=1, keepdims=False)
    else:
        cut = lambda s: jnp.take(tables, jnp.minimum(s + n * jnp.arange(size), batch - 1), axis=0)
    return jax.tree.map(lambda t: jnp.swapaxes(t, 0, 1).reshape(n * size)[:batch],
                        jax.lax.map(lambda s: terms_fn(cut(s)), jnp.arange(n)))
