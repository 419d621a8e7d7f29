"""Proposal kernels of the annealer: how a chain's candidate is drawn from its solution.

A kernel is a pure function ``kernel(key, x, scale, low, high) -> x'`` of one chain's flat solution
``x`` (D,), a step ``scale`` (a fraction of the box, or of the cycle for a phase shift) and the
box, returning a candidate inside ``[low, high]``. The annealer draws one kernel per proposal from
a mixture (``parse_mixture``: ``"bump:0.5,function:0.3,values:0.2"``) and passes it its scale.

Every kernel here is symmetric, ``q(x' | x) = q(x | x')``, so the plain Metropolis rule samples the
Boltzmann distribution inside the box with no correction:

* ``values``: a Gaussian (or Cauchy) step on each coordinate with probability ``move_fraction``
  (every coordinate when 1; one at least), reflected back into the box coordinate by
  coordinate (a reflected random walk is symmetric).
* The table kernels see the solution as a periodic control table (``table_shape`` = (functions,
  values per cycle)) and change one *group* of its functions by the same amount:

  - groups: one function (``function``, ``bump``, ``shift``); a leg's function and the same
    function of its mirror leg (``mirror-...``: L1 with R1, ...); the same function of the legs of
    one half of the alternating gait (``tetrapod-...``: the spiders' tetrapods L1 L3 R2 R4, or L2 L4
    R1 R3). The legs are the model's (``spider_mjx.legs.Legs``, which the run gives the annealer);
    functions are leg-major, ``functions / legs`` per leg, as both spiders lay them out.
  - moves: ``function``: an independent Gaussian step on each value of the function;
    ``bump``: a smooth periodic bump (a Gaussian of random centre and of a width of 1 tick to a
    quarter cycle, wrapped around the cycle) of Gaussian amplitude, added to the function;
    ``shift``: the function rotated by a whole number of ticks (between 1 and ``scale`` of a
    cycle, either way), which keeps its shape and its bounds.

  A step that moves several values together (a bump, or one step shared by a group) moves along
  a line; the step length is reflected back into that line's segment inside the box, which is
  the same segment seen from either end of the move, so the kernel stays symmetric (reflecting
  each value on its own would not be). A phase shift is a permutation drawn with its inverse's
  probability.

* ``de`` (differential evolution, ter Braak 2006, DE-MC): a *population* kernel. It
  steps along the difference ``x_a - x_b`` of two other chains of the chain's group (the
  annealer draws them; ``difference`` below), restricted to the coordinates moved with
  probability ``move_fraction`` (one at least; DREAM's crossover), with a length of
  ``gamma = 2.38 / sqrt(2 m)`` differences (``m`` moved coordinates; ter Braak's optimal
  length for a Gaussian target), or of one whole difference with probability ``JUMP_PROBABILITY``
  (the jump between modes), jittered by ``JITTER`` and of either sign. The step moves along a
  line, reflected into that line's segment inside the box as for a bump: symmetric, given the
  other chains. Its steps shrink and turn with the group: the chains' spread teaches it the
  landscape's scales and the directions along which the good solutions lie. (The annealer keeps
  the product of the chains' Boltzmann distributions exact by letting only one half of a group
  use it at a time, its partners drawn from the other half, which then makes no population move.)
* ``de-whole``: ``de`` without the crossover, every coordinate along the whole difference
  (``m = D``): the same for any rotation of the coordinates, so it follows a valley that runs
  diagonally (a population kernel too).
* ``covariance`` (adaptive Metropolis, Haario et al. 2001, with the population's covariance as
  adaptive SMC samplers learn it, Jasra et al. 2011): a Gaussian step whose covariance the
  annealer learns from the chains of the group every ``covariance_interval`` iterations and
  holds fixed in between (``direction`` below: the annealer draws it), of length
  ``2.38 / sqrt(D)`` times the square root of the chain's temperature over the group's at the
  estimate, reflected along its line into the box. The covariance does not depend on the chain's
  solution, so the move is symmetric; any chain may draw it at any iteration.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx.legs import Legs

Kernel = Callable[..., jax.Array]
"""``(key, x (D,), scale (), low (D,), high (D,)) -> x' (D,)``; a population kernel takes ``difference`` (D,) after,
a learned one its drawn step ``direction`` (D,)."""
GROUPS = ("", "mirror-", "tetrapod-")
MOVES = ("function", "bump", "shift")
TABLE_KERNELS = tuple(group + move for group in GROUPS for move in MOVES)
POPULATION_KERNELS = ("de", "de-whole")
"""Kernels that move along the difference of two other chains of the group."""
LEARNED_KERNELS = ("covariance",)
"""Kernels that step with the covariance the annealer learns from the group."""
NAMES = ("values",) + TABLE_KERNELS + POPULATION_KERNELS + LEARNED_KERNELS
"""Every kernel name a mixture may use."""
JUMP_PROBABILITY = 0.1
"""de: the share of its steps that are one whole difference long (ter Braak's jumps between modes)."""
JITTER = 0.1
"""de: the relative spread of its step length."""
COVARIANCE_FLOOR = 0.01
"""covariance: the learned covariance's diagonal floor, a share of each coordinate's variance in the group."""
MAX_SCALE = {"shift": 0.5}
"""The largest scale of a move (a phase shift: half a cycle); the others: the whole box."""


def reflect(x, low, high):
    """Fold x into [low, high] by mirror reflection at both bounds (a triangle wave); low where they coincide."""
    span = high - low
    safe = jnp.where(span > 0, span, 1.0)
    t = jnp.mod(x - low, 2.0 * safe)
    return jnp.where(span > 0, low + jnp.where(t > safe, 2.0 * safe - t, t), low)


@dataclasses.dataclass(frozen=True)
class Mixture:
    """Kernels and the probability of each (summing to 1)."""

    names: tuple[str, ...]
    probabilities: tuple[float, ...]

    @property
    def population(self) -> np.ndarray:
        """(kernels,) bool: which kernels move along the differences of other chains."""
        return np.array([n in POPULATION_KERNELS for n in self.names])

    @property
    def learned(self) -> np.ndarray:
        """(kernels,) bool: which kernels step with the group's learned covariance."""
        return np.array([n in LEARNED_KERNELS for n in self.names])

    def max_scales(self) -> np.ndarray:
        """(kernels,) the largest scale of each kernel."""
        return np.array([MAX_SCALE.get(n.split("-")[-1], 1.0) for n in self.names], np.float32)


def parse_mixture(spec: str) -> Mixture:
    """``"name:probability,..."`` (a bare name: an equal share of what the others leave) as a Mixture.

    Refuses (one sentence) an unknown kernel, a repeated one, or a probability that is not positive.
    ``check_table`` says whether a table can take a table kernel.
    """
    names, given = [], []
    for part in (p.strip() for p in str(spec).split(",")):
        name, _, share = part.partition(":")
        name = name.strip()
        if name not in NAMES:
            raise ValueError(f"proposal names an unknown kernel {name!r}; choose from: {', '.join(NAMES)}.")
        if name in names:
            raise ValueError(f"proposal names kernel {name!r} twice.")
        value = None
        if share.strip():
            try:
                value = float(share)
            except ValueError:
                value = math.nan
            if not (0 < value < math.inf):
                raise ValueError(f"proposal gives kernel {name!r} a probability that is not a positive number: "
                                 f"{share.strip()!r}.")
        names.append(name)
        given.append(value)
    fixed = sum(v for v in given if v is not None)
    bare = sum(v is None for v in given)
    if bare and fixed >= 1:
        raise ValueError(f"proposal {spec!r} leaves no probability for the kernels without one.")
    filled = [v if v is not None else (1.0 - fixed) / bare for v in given]
    total = sum(filled)
    return Mixture(tuple(names), tuple(v / total for v in filled))


def check_table(name: str, table_shape: tuple[int, int] | None, legs: Legs | None) -> None:
    """Refuse (one sentence) the table kernel ``name`` on solutions of ``table_shape`` (None: not a table) of a body
    with ``legs`` (None: not given)."""
    if name in ("values",) + POPULATION_KERNELS + LEARNED_KERNELS:
        return
    if table_shape is None:
        raise ValueError(f"proposal kernel {name!r} needs the solution's table shape (table_shape = (functions, "
                         "values per cycle)).")
    functions, _ = table_shape
    if not name.startswith(("mirror-", "tetrapod-")):
        return
    if legs is None:
        raise ValueError(f"proposal kernel {name!r} groups functions by leg: it needs the body's legs (legs).")
    if functions % legs.count:
        raise ValueError(f"proposal kernel {name!r} groups functions by leg: the table's {functions} functions are "
                         f"not a multiple of the {legs.count} legs.")


def group_rows(group: str, functions: int, legs: Legs | None) -> np.ndarray:
    """(groups, functions) bool: the functions each group of the kind moves together (``legs``: the body's, for the
    leg groups)."""
    if group == "":
        return np.eye(functions, dtype=bool)
    per_leg = functions // legs.count
    sets = legs.mirrored() if group == "mirror-" else legs.alternating
    rows = np.zeros((len(sets) * per_leg, functions), bool)
    for i, legs in enumerate(sets):
        for j in range(per_leg):
            rows[i * per_leg + j, [leg * per_leg + j for leg in legs]] = True
    return rows


def moved_coordinates(k_mask, k_one, dim: int, move_fraction: float) -> jax.Array:
    """(dim,) bool: each coordinate with probability ``move_fraction``, and one drawn at random in any case."""
    moved = jax.random.uniform(k_mask, (dim,)) < move_fraction
    return moved | (jnp.arange(dim) == jax.random.randint(k_one, (), 0, dim))


def values_kernel(move_fraction: float, tails: str = "gaussian") -> Kernel:
    """A step of scale ``scale * (high - low)`` on each coordinate with probability ``move_fraction`` (and on one
    coordinate drawn at random in any case, so no proposal repeats the solution), reflected into the box: Gaussian,
    or Cauchy (``tails="cauchy"``: heavy tails, whose rare long jumps cross to distant basins, as the visiting
    distribution of generalised simulated annealing does)."""
    draw = jax.random.cauchy if tails == "cauchy" else jax.random.normal

    def kernel(key, x, scale, low, high):
        k_move, k_mask, k_one = jax.random.split(key, 3)
        noise = draw(k_move, x.shape, x.dtype) * scale * (high - low)
        if move_fraction < 1.0:
            noise = jnp.where(moved_coordinates(k_mask, k_one, x.shape[0], move_fraction), noise, 0.0)
        return reflect(x + noise, low, high)

    return kernel


def line_segment(x, direction, low, high):
    """(t_low <= 0, t_high >= 0): the steps t for which ``x + t * direction`` stays inside the box."""
    moving = direction != 0
    safe = jnp.where(moving, direction, 1.0)
    a, b = (low - x) / safe, (high - x) / safe
    return (jnp.max(jnp.where(moving, jnp.minimum(a, b), -jnp.inf)),
            jnp.min(jnp.where(moving, jnp.maximum(a, b), jnp.inf)))


def differential_kernel(move_fraction: float) -> Kernel:
    """The ``de`` kernel: a step along ``difference`` (two other chains' solutions, x_a - x_b) on the coordinates
    moved with probability ``move_fraction`` (and one at random in any case), ``2.38 / sqrt(2 m)`` differences long
    (``m`` moved coordinates), or one difference with probability ``JUMP_PROBABILITY``, of random sign, reflected
    along its line into the box."""

    def kernel(key, x, scale, low, high, difference):
        k_mask, k_one, k_jump, k_length, k_sign = jax.random.split(key, 5)
        moved = moved_coordinates(k_mask, k_one, x.shape[0], move_fraction) if move_fraction < 1.0 else True
        direction = jnp.where(moved, difference, 0.0)
        m = jnp.maximum(jnp.sum(direction != 0), 1).astype(jnp.float32)
        gamma = jnp.where(jax.random.uniform(k_jump) < JUMP_PROBABILITY, 1.0, 2.38 / jnp.sqrt(2.0 * m))
        sign = jnp.where(jax.random.bernoulli(k_sign), 1.0, -1.0)
        length = sign * gamma * (1.0 + JITTER * jax.random.normal(k_length))
        t_low, t_high = line_segment(x, direction, low, high)
        t = jnp.where(jnp.isfinite(t_high), reflect(length, t_low, t_high), 0.0)
        return jnp.clip(x + t * direction, low, high)

    return kernel


def learned_kernel() -> Kernel:
    """The ``covariance`` kernel: the step ``direction`` the annealer drew from the group's learned covariance (already
    of its length), reflected along its line into the box."""

    def kernel(key, x, scale, low, high, direction):
        t_low, t_high = line_segment(x, direction, low, high)
        t = jnp.where(jnp.isfinite(t_high), reflect(jnp.ones((), x.dtype), t_low, t_high), 0.0)
        return jnp.clip(x + t * direction, low, high)

    return kernel


def learn_covariance(x: jax.Array, groups: int) -> tuple[jax.Array, jax.Array]:
    """(factor F (groups, D, k), diagonal (groups, D)) of the ``groups`` groups of consecutive rows of ``x`` (chains,
    D): the covariance of each group's solutions as ``F F^T`` (its centred solutions over sqrt(size - 1), k = size,
    where the group has no more chains than coordinates; else the Cholesky factor of the covariance, k = D), and the
    standard deviations of a diagonal floor of ``COVARIANCE_FLOOR`` of each coordinate's variance, so that a direction
    the group has lost is still searched."""
    chains, dim = x.shape
    size = chains // groups
    grouped = x.reshape(groups, size, dim)
    centred = grouped - jnp.mean(grouped, axis=1, keepdims=True)
    denominator = max(size - 1, 1)
    variance = jnp.sum(centred**2, axis=1) / denominator
    if size <= dim:
        factor = jnp.swapaxes(centred, 1, 2) / math.sqrt(denominator)
    else:
        covariance = jnp.einsum("gnd,gne->gde", centred, centred) / denominator
        jitter = 1e-6 * jnp.mean(variance, axis=1) + 1e-30
        factor = jnp.linalg.cholesky(covariance + jitter[:, None, None] * jnp.eye(dim, dtype=x.dtype))
        factor = jnp.where(jnp.isfinite(factor), factor, 0.0)
    return factor, jnp.sqrt(COVARIANCE_FLOOR * variance)


def covariance_steps(keys: jax.Array, factor: jax.Array, diagonal: jax.Array, length: jax.Array) -> jax.Array:
    """(chains, D) each chain's draw ``length * (F z + diagonal * z')`` (z, z' standard normal, from the chain's own
    key) from its group's learned covariance (``learn_covariance``; ``length`` (chains,)), computed group by group
    as one matrix product each."""
    groups, dim, rank = factor.shape
    chains = keys.shape[0]

    def normals(key):
        k_rank, k_diagonal = jax.random.split(jax.random.fold_in(key, 3))
        return jax.random.normal(k_rank, (rank,)), jax.random.normal(k_diagonal, (dim,))

    z, z_diagonal = jax.vmap(normals)(keys)
    size = chains // groups
    steps = jnp.einsum("gdk,gnk->gnd", factor, z.reshape(groups, size, rank)).reshape(chains, dim)
    steps = steps + jnp.repeat(diagonal, size, axis=0) * z_diagonal
    return steps * length[:, None]


def table_kernel(name: str, table_shape: tuple[int, int], legs: Legs | None) -> Kernel:
    """The kernel ``name`` (one of ``TABLE_KERNELS``) on solutions that are flat tables of ``table_shape`` of a body
    with ``legs``."""
    check_table(name, table_shape, legs)
    functions, values = table_shape
    group = next(g for g in GROUPS[::-1] if name.startswith(g))
    move = name[len(group):]
    rows = jnp.asarray(group_rows(group, functions, legs))
    ticks = jnp.arange(values, dtype=jnp.float32)
    max_width = max(1.0, values / 4)

    def kernel(key, x, scale, low, high):
        k_group, k_move, k_centre, k_width = jax.random.split(key, 4)
        table, lo, hi = (a.reshape(table_shape) for a in (x, low, high))
        moved = rows[jax.random.randint(k_group, (), 0, rows.shape[0])][:, None]  # (functions, 1)
        if move == "shift":
            reach = jnp.maximum(1, jnp.ceil(scale * values)).astype(jnp.int32)
            size = jax.random.randint(k_move, (), 1, reach + 1)
            sign = jnp.where(jax.random.bernoulli(k_width), 1, -1)
            rolled = jnp.take(table, (jnp.arange(values) - sign * size) % values, axis=1)
            return jnp.where(moved, rolled, table).reshape(x.shape)
        room_down = jnp.where(moved, lo - table, -jnp.inf)  # how far each moved value may go down (<= 0) ...
        room_up = jnp.where(moved, hi - table, jnp.inf)  # ... and up (>= 0)
        if move == "function":  # one line per value: the group's functions move together
            span = jnp.sum(jnp.where(moved, hi - lo, 0.0), axis=0) / jnp.sum(moved)
            step = jax.random.normal(k_move, (values,)) * scale * span
            length = reflect(step, jnp.max(room_down, axis=0), jnp.min(room_up, axis=0))
            return (table + jnp.where(moved, length[None, :], 0.0)).reshape(x.shape)
        centre = jax.random.uniform(k_centre, (), maxval=values)
        width = jnp.exp(jax.random.uniform(k_width, (), minval=0.0, maxval=math.log(max_width)))
        gap = jnp.abs(ticks - centre)
        gap = jnp.minimum(gap, values - gap)
        shape = jnp.exp(-0.5 * (gap / width) ** 2)  # (values,) peak 1
        along = moved & (shape[None, :] > 1e-6)
        down = jnp.where(along, room_down / jnp.where(along, shape, 1.0), -jnp.inf)
        up = jnp.where(along, room_up / jnp.where(along, shape, 1.0), jnp.inf)
        amplitude = jax.random.normal(k_move, ()) * scale * jnp.mean(high - low)
        length = reflect(amplitude, jnp.max(down), jnp.min(up))
        return jnp.clip(table + jnp.where(moved, length * shape[None, :], 0.0), lo, hi).reshape(x.shape)

    return kernel


def kernels(mixture: Mixture, table_shape: tuple[int, int] | None, legs: Legs | None, move_fraction: float,
            tails: str = "gaussian") -> tuple[Kernel, ...]:
    """The kernel functions of a mixture, in its order (``table_shape`` and ``legs``: the table kernels';
    ``move_fraction``: the values and de kernels'; ``tails``: the values kernel's)."""

    def one(name):
        if name == "values":
            return values_kernel(move_fraction, tails)
        if name == "de":
            return differential_kernel(move_fraction)
        if name == "de-whole":
            return differential_kernel(1.0)
        if name == "covariance":
            return learned_kernel()
        return table_kernel(name, table_shape, legs)

    return tuple(one(name) for name in mixture.names)
