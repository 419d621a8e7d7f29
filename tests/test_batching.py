"""Evaluating a population in pieces: slices that keep the order of candidates."""

import jax.numpy as jnp
import numpy as np

from spider_mjx import batching


def test_in_slices_keeps_order_and_pads_to_equal_slices():
    seen = []

    def terms_fn(t):
        seen.append(t.shape[0])
        return {"sum": t.sum(axis=1), "first": t[:, 0]}

    tables = jnp.arange(7 * 2, dtype=jnp.float32).reshape(7, 2)
    sliced = batching.in_slices(terms_fn, tables, largest=3)
    np.testing.assert_array_equal(np.asarray(sliced["sum"]), np.asarray(tables.sum(axis=1)))
    np.testing.assert_array_equal(np.asarray(sliced["first"]), np.asarray(tables[:, 0]))
    assert seen == [3]  # three slices of 3 (two padding rows dropped), traced once by lax.map
    assert batching.in_slices(terms_fn, tables, largest=7)["sum"].shape == (7,) and seen[-1] == 7
    divisible = tables[:6]
    sliced = batching.in_slices(terms_fn, divisible, largest=2)
    np.testing.assert_array_equal(np.asarray(sliced["first"]), np.asarray(divisible[:, 0]))
    assert seen[-1] == 2


def test_evaluation_memory_grows_with_the_batch_and_a_cpu_sets_no_micro_batch():
    def terms_fn(t):
        return {"sum": jnp.sum(jnp.sin(t) ** 2, axis=(1, 2))}

    small, large = batching.evaluation_bytes(terms_fn, (4, 8), 16), batching.evaluation_bytes(terms_fn, (4, 8), 64)
    assert large - small >= 48 * 4 * 8 * 4  # at least the 48 more float32 tables it takes as arguments
    assert batching.auto_micro_batch(terms_fn, (4, 8), 64) is None  # a CPU reports no device memory limit
