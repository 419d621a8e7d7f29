"""Several devices: the evaluation split by chain, the optimizer whole on every device; same seed, same bits.

With more than one device, ``driver.run`` keeps the optimizer's state whole on every device
(:func:`replicate`) and splits only the batched evaluation over them (:func:`split_evaluation`: a
``shard_map`` over the chain axis, one mesh axis ``chains``), so every device simulates its own chains
with a one-device program while the optimizer's update runs as it does on one device. Two things make
the bits those of one device:

* an update that mixes chains (an evolution strategy's tell, a group's mean) partitioned over the
  devices would sum in another order; computed whole it does not;
* XLA rewrites arithmetic on constants (a division by a constant into a multiplication by its
  reciprocal, constants folded ahead) differently in a one-device program and in one compiled for
  several; a model passes the constants of its physics through :func:`runtime_values`, which hides
  them from those rewrites. The point-mass spider's physics does, and gives the same bits on any number
  of devices. MJX's physics (the rigid spider) rounds by the program that simulates a device's candidates:
  its bits depend on how many it simulates at once and whether in a loop, not on the device count. Given a
  micro-batch (``objective.energy_function``), every device simulates its share by the same loop over that many
  at a time, and the bits are those of one device (docs/devices.md).

A chain count that does not divide over the devices is refused with the numbers to use instead.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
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


def device_share(chains: int) -> int:
    """The chains each device evaluates (``split_evaluation``)."""
    return chains // jax.device_count()


def runtime_values(tree):
    """``tree``'s leaves (arrays or scalars) as values computed at run time, not constants XLA may rewrite.

    Inside a jitted function, call it on the constants a computation closes over (the point-mass spider's
    geometry and start): behind ``lax.optimization_barrier`` XLA cannot fold them or turn a division by one into a
    multiplication by its reciprocal, rewrites it makes differently in a one-device program and in one
    partitioned over several devices. With them, the arithmetic, and so every bit, is the same on 1 or N
    devices.
    """
    leaves, treedef = jax.tree.flatten(tree)
    return jax.tree.unflatten(treedef, jax.lax.optimization_barrier([jnp.asarray(leaf) for leaf in leaves]))


def _is_key(leaf) -> bool:
    return isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def replicate(tree, mesh: Mesh):
    """Every array of ``tree`` whole on every device of the mesh (PRNG keys included).

    Every process holds the whole (identical) value and places it on its own devices, so the same code
    serves one process and several (``jax.distributed``).
    """
    whole = NamedSharding(mesh, PartitionSpec())

    def place(leaf):
        if _is_key(leaf):
            impl = jax.random.key_impl(leaf)
            return jax.random.wrap_key_data(place(jax.random.key_data(leaf)), impl=impl)
        value = np.asarray(leaf)
        return jax.make_array_from_callback(value.shape, whole, lambda index: value[index])

    return jax.tree.map(place, tree)


def split_evaluation(energy_fn, mesh: Mesh):
    """``energy_fn(x[, chain_params])`` with each device evaluating its own block of chains (``shard_map``).

    Inputs and outputs are whole arrays on every device (what the optimizer computes with them stays
    whole: partitioned, its sums would run in another order); arrays whose leading axis is the chain axis
    are split over the devices, the rest is given to each whole. The chain count must divide over the
    devices (``check_divisible``).
    """
    whole = NamedSharding(mesh, PartitionSpec())
    split = PartitionSpec("chains")

    def evaluate(x, *chain_params):
        chains = x.shape[0]
        specs = jax.tree.map(lambda leaf: split if jnp.ndim(leaf) and leaf.shape[0] == chains else PartitionSpec(),
                             chain_params)
        per_device = jax.shard_map(energy_fn, mesh=mesh, in_specs=(split, *specs), out_specs=split, check_vma=False)
        inputs = jax.lax.with_sharding_constraint((x, *chain_params), whole)
        return jax.lax.with_sharding_constraint(per_device(*inputs), whole)

    return evaluate


def to_host(tree):
    """Numpy copies of (possibly multi-process) arrays: gathered from every process when needed."""
    def gather(leaf):
        if _is_key(leaf):
            impl = jax.random.key_impl(leaf)
            return jax.random.wrap_key_data(np.asarray(gather(jax.random.key_data(leaf))), impl=impl)
        if not isinstance(leaf, jax.Array) or leaf.is_fully_addressable:
            return np.asarray(leaf)
        if leaf.sharding.is_fully_replicated:  # whole on this process's devices too
            return np.asarray(leaf.addressable_data(0))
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
