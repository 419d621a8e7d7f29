"""The population axis sharded over every visible device (one mesh axis, ``chains``).

Each chain's computation is independent and seeded by its own PRNG stream, so sharding changes
where a chain runs, not what it decides: on the CPU with 4 forced host devices the annealer's
states are bitwise those of one device for Rastrigin and for the point-mass spider, whose
energies differ only in the last float32 bits (XLA vectorises its physics by batch width). A
chain count that does not divide over the devices is refused with the numbers to use instead.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def chain_mesh(devices=None) -> Mesh:
    return Mesh(np.asarray(devices if devices is not None else jax.devices()), ("chains",))


def check_divisible(chains: int, mesh: Mesh) -> None:
    n = mesh.devices.size
    if chains % n:
        lower, upper = (chains // n) * n, -(-chains // n) * n
        raise ValueError(f"{chains} chains do not divide over {n} devices; use a multiple of {n} "
                         f"(e.g. {lower or n} or {upper}).")


def shard_chains(tree, mesh: Mesh, chains: int):
    """Place every array whose leading axis is the chain axis across the mesh; replicate the rest."""
    split = NamedSharding(mesh, PartitionSpec("chains"))
    whole = NamedSharding(mesh, PartitionSpec())

    def place(leaf):
        if leaf is None:
            return None
        leaf = leaf if isinstance(leaf, jax.Array) else jax.numpy.asarray(leaf)
        return jax.device_put(leaf, split if leaf.ndim and leaf.shape[0] == chains else whole)

    return jax.tree.map(place, tree)
