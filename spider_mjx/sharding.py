"""The population axis sharded over every visible device (one mesh axis, ``chains``).

Each chain's computation is independent and seeded by its own PRNG stream, so sharding changes
where a chain runs, not what it draws. A simulated spider's energies may still differ in their
last float32 bits: the partitioned program is compiled apart from the one-device program, and its
arithmetic need not round alike (the per-device batch width alone does not do it: one device gives
the same bits for 8 candidates at once and in four batches of 2). An acceptance that hangs on those
bits could then go the other way (tests/test_sharding.py checks the decisions; docs/devices.md).
A chain count that does not divide over the devices is refused with the numbers to use instead.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def chain_mesh(devices=None) -> Mesh:
    return Mesh(np.asarray(devices if devices is not None else jax.devices()), ("chains",))


def check_divisible(chains: int, mesh: Mesh) -> None:
    n = mesh.devices.size
    if chains % n:
        lower, upper = (chains // n) * n, -(-chains // n) * n
        raise ValueError(f"{chains} chains do not divide over {n} devices; use a multiple of {n} "
                         f"(e.g. {lower or n} or {upper}).")


def _is_key(leaf) -> bool:
    return isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def shard_chains(tree, mesh: Mesh, chains: int):
    """Place every array whose leading axis is the chain axis across the mesh; replicate the rest.

    Every process holds the whole (identical) value; each device takes its own rows of it, so the
    same code serves one process and several (``jax.distributed``).
    """
    split = NamedSharding(mesh, PartitionSpec("chains"))
    whole = NamedSharding(mesh, PartitionSpec())

    def place(leaf):
        if _is_key(leaf):
            impl = jax.random.key_impl(leaf)
            return jax.random.wrap_key_data(place(jax.random.key_data(leaf)), impl=impl)
        value = np.asarray(leaf)
        target = split if value.ndim and value.shape[0] == chains else whole
        return jax.make_array_from_callback(value.shape, target, lambda index: value[index])

    return jax.tree.map(place, tree)


def to_host(tree):
    """Numpy copies of (possibly multi-process) arrays: gathered from every process when needed."""
    def gather(leaf):
        if _is_key(leaf):
            impl = jax.random.key_impl(leaf)
            return jax.random.wrap_key_data(np.asarray(gather(jax.random.key_data(leaf))), impl=impl)
        if not isinstance(leaf, jax.Array) or leaf.is_fully_addressable:
            return np.asarray(leaf)
        return np.asarray(multihost_utils.process_allgather(leaf, tiled=True))

    return jax.tree.map(gather, tree)


def is_writer() -> bool:
    """Only process 0 writes the run directory."""
    return jax.process_index() == 0


def initialize(coordinator_address: str | None, num_processes: int | None, process_id: int | None) -> None:
    """Join a multi-process run: from the flags when given, else from the environment (SLURM, ...)."""
    if coordinator_address is None and num_processes is None and process_id is None:
        if not any(k in os.environ for k in ("JAX_COORDINATOR_ADDRESS", "SLURM_JOB_ID", "OMPI_COMM_WORLD_SIZE")):
            return
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU processes talk through gloo
    jax.distributed.initialize(coordinator_address=coordinator_address, num_processes=num_processes,
                               process_id=process_id)
