"""Periodic control tables: (functions, values) arrays that repeat once per cycle.

A table row is one control function (a muscle or a motor); its ``values`` entries are applied in
turn, each for an equal share of the cycle, and the table repeats (the paper's cycle is 1 s).
"""

import jax.numpy as jnp


def smoothness(table, xp=jnp):
    """The paper's Eu: sum over control functions of mean |first| + mean |second| cyclic difference.

    ``table`` is (..., F, V); returns (...). Zero for constant functions. ``xp`` is the array
    module (jax.numpy, or numpy on the host).
    """
    ahead, behind = xp.roll(table, -1, axis=-1), xp.roll(table, 1, axis=-1)
    first = xp.mean(xp.abs(ahead - table), axis=-1)
    second = xp.mean(xp.abs(ahead - 2.0 * table + behind), axis=-1)
    return xp.sum(first + second, axis=-1)
