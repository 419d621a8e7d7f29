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
