"""The annealer's proposal kernels, adapted step sizes and restarts from the population; the Fourier controls."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spider_mjx import anneal, controls, driver, functions, proposals
from spider_mjx.anneal import AnnealConfig
from spider_mjx.legs import SPIDER, Legs

from test_anneal import constant, leaves_equal, paper

SHAPE = (8, 8)  # a table of 8 functions (one per leg) of 8 values
SMOOTH_KERNELS = [n for n in proposals.NAMES if not n.endswith("shift")
                  and n not in proposals.POPULATION_KERNELS + proposals.LEARNED_KERNELS]


def flat_run(name, x0, iterations, **settings):
    cfg = AnnealConfig(low=0.0, high=1.0, initial_temperature=1.0, rejection_ratio=1.0, iterations=iterations,
                       chunk_size=iterations, proposal=name, table_shape=SHAPE, legs=SPIDER, step_size=1.0,
                       min_step_size=0.2,
                       **settings)
    return anneal.run(constant(0.0), x0, key=3, config=cfg)


@pytest.mark.parametrize("name, tails", [(n, "gaussian") for n in SMOOTH_KERNELS] + [("values", "cauchy")])
def test_every_kernel_keeps_the_uniform_distribution_of_the_box(name, tails):
    """A symmetric kernel leaves the uniform distribution of the box unchanged on a flat energy (every proposal is
    accepted); a clipped bump or a bump reflected value by value would pile mass onto the bounds or off them."""
    x0 = jax.random.uniform(jax.random.key(0), (1024, 64))
    x = np.asarray(flat_run(name, x0, 300, step_tails=tails, move_fraction=0.1).x)
    assert x.min() >= 0.0 and x.max() <= 1.0
    counts, _ = np.histogram(x, bins=10, range=(0, 1))
    expected = x.size / 10
    # The values of one chain move together, so the counts vary more than independent draws would: 5% of a bin.
    assert np.all(np.abs(counts - expected) < 0.05 * expected), (name, counts / expected)
    assert np.mean((x == 0.0) | (x == 1.0)) < 1e-3


def test_a_clipped_bump_fails_the_uniformity_check():
    """The check above can fail: a bump clipped into the box instead of reflected along its line piles values
    onto the bounds."""
    bump = proposals.table_kernel("bump", SHAPE, SPIDER)

    def clipped(key, x, scale, low, high):
        return jnp.clip(x + 5.0 * (bump(key, x, scale, low, high) - x) + 0.3 * scale, low, high)

    cfg = AnnealConfig(low=0.0, high=1.0, initial_temperature=1.0, rejection_ratio=1.0, iterations=300,
                       chunk_size=300, proposal=((clipped, 1.0),), step_size=1.0, min_step_size=0.2)
    x0 = jax.random.uniform(jax.random.key(0), (1024, 64))
    x = np.asarray(anneal.run(constant(0.0), x0, key=3, config=cfg).x)
    assert np.mean((x == 0.0) | (x == 1.0)) > 0.05


@pytest.mark.parametrize("name", ["shift", "mirror-shift", "tetrapod-shift"])
def test_a_phase_shift_rotates_the_moved_functions_and_keeps_the_others(name):
    kernel = proposals.table_kernel(name, SHAPE, SPIDER)
    table = jax.random.uniform(jax.random.key(1), SHAPE)
    low, high = jnp.zeros(64), jnp.ones(64)
    moved_rows = set()
    for i in range(40):
        out = np.asarray(kernel(jax.random.key(i), table.reshape(-1), 0.5, low, high)).reshape(SHAPE)
        rows = [r for r in range(SHAPE[0]) if not np.array_equal(out[r], np.asarray(table[r]))]
        assert len(rows) == {"shift": 1, "mirror-shift": 2, "tetrapod-shift": 4}[name]
        for r in rows:  # a rotation of the same values, by the same ticks for every moved row
            assert sorted(out[r]) == sorted(np.asarray(table[r]))
        shifts = {next(s for s in range(1, SHAPE[1]) if np.array_equal(np.roll(np.asarray(table[r]), s), out[r]))
                  for r in rows}
        assert len(shifts) == 1
        moved_rows.add(tuple(rows))
    if name == "mirror-shift":
        assert moved_rows <= {(0, 4), (1, 5), (2, 6), (3, 7)}
    if name == "tetrapod-shift":
        assert moved_rows <= {(0, 2, 5, 7), (1, 3, 4, 6)}


HEXAPOD = Legs(("L1", "L2", "L3", "R1", "R2", "R3"), ((0, 2, 4), (1, 3, 5)), "alternating tripod")


@pytest.mark.parametrize("name, sets", [("mirror-shift", {(0, 3), (1, 4), (2, 5)}),
                                        ("tetrapod-shift", {(0, 2, 4), (1, 3, 5)})])
def test_leg_groups_come_from_the_body_a_hexapod_moves_its_mirror_pairs_and_tripods(name, sets):
    kernel = proposals.table_kernel(name, (12, 8), HEXAPOD)  # two functions per leg, leg-major
    table = jax.random.uniform(jax.random.key(2), (12, 8))
    seen = set()
    for i in range(40):
        out = np.asarray(kernel(jax.random.key(i), table.reshape(-1), 0.5, jnp.zeros(96), jnp.ones(96))).reshape(12, 8)
        rows = [r for r in range(12) if not np.array_equal(out[r], np.asarray(table[r]))]
        legs = tuple(sorted({r // 2 for r in rows}))
        assert legs in sets and len({r % 2 for r in rows}) == 1  # one function of each leg of one group
        seen.add(legs)
    assert seen == sets


@pytest.mark.parametrize("names, halves, said", [
    (("L1", "L2", "R1"), ((0,), (1, 2)), "even number of distinct names"),
    (("L1", "L1", "R1", "R2"), ((0, 2), (1, 3)), "even number of distinct names"),
    (("L1", "L2", "R1", "R2"), ((0, 2), (1,)), "share out legs 0..3"),
])
def test_a_body_whose_legs_do_not_pair_up_is_refused(names, halves, said):
    with pytest.raises(ValueError, match=said):
        Legs(names, halves, "alternating")


@pytest.mark.parametrize("name", ["bump", "mirror-function", "tetrapod-bump"])
def test_group_kernels_move_the_functions_of_a_group_by_the_same_change(name):
    kernel = proposals.table_kernel(name, SHAPE, SPIDER)
    table = jnp.full(SHAPE, 0.5)
    out = np.asarray(kernel(jax.random.key(4), table.reshape(-1), 0.1, jnp.zeros(64), jnp.ones(64))).reshape(SHAPE)
    change = out - 0.5
    rows = [r for r in range(SHAPE[0]) if np.any(change[r] != 0)]
    assert len(rows) == {"bump": 1, "mirror-function": 2, "tetrapod-bump": 4}[name]
    for r in rows:
        np.testing.assert_allclose(change[r], change[rows[0]], atol=1e-6)
    if name.endswith("bump"):  # one smooth bump: a single peak around the cycle
        a = np.abs(change[rows[0]])
        assert np.sum((a > np.roll(a, 1)) & (a >= np.roll(a, -1))) == 1


def test_one_fifth_adaptation_settles_at_its_target_acceptance_on_a_quadratic():
    cfg = paper(low=-5.0, high=5.0, initial_temperature=1e-3, cooling_factor=1.0, rejection_ratio=1.0,
                       step_adaptation="one-fifth", target_acceptance=0.2, adaptation_rate=0.1, iterations=1500,
                       chunk_size=500)
    x0 = jax.random.uniform(jax.random.key(0), (256, 5), minval=-5, maxval=5)
    result = anneal.run(functions.sphere, x0, key=1, config=cfg)
    late = result.history["acceptance_ratio"][-1]  # the last chunk of 500 proposals, per chain
    assert abs(float(np.mean(late)) - 0.2) < 0.02
    # The chains sample the Boltzmann distribution of T = 1e-3, mean energy D T / 2, with scales of its width.
    assert abs(float(np.mean(np.asarray(result.energy))) - 2.5e-3) < 0.5e-3
    assert float(np.max(np.asarray(result.state.step_scale))) < 1e-2


def test_each_kernel_of_a_mixture_adapts_its_own_scale():
    """A kernel whose moves are always refused shrinks to the smallest scale; one whose moves pass grows."""
    def refused(key, x, scale, low, high):
        return jnp.clip(x + 1.0, low, high)  # to the upper bound, where the energy below is +inf

    def kept(key, x, scale, low, high):
        return x

    def energy(x):
        return jnp.where(jnp.any(x >= 1.0, axis=1), jnp.inf, 0.0)

    cfg = paper(low=0.0, high=1.0, initial_temperature=1.0, rejection_ratio=1.0, iterations=400,
                       chunk_size=400, step_adaptation="one-fifth", proposal=((refused, 0.5), (kept, 0.5)))
    result = anneal.run(energy, jnp.full((16, 2), 0.5), key=0, config=cfg)
    scales = np.asarray(result.state.step_scale)
    np.testing.assert_allclose(scales[:, 0], cfg.min_step_size, rtol=1e-5)
    np.testing.assert_allclose(scales[:, 1], 1.0, rtol=1e-5)


def restart_config(**settings):
    settings = {"iterations": 120, "chunk_size": 40, "initial_temperature": 0.01, **settings}
    return dataclasses.replace(anneal.PER_CHAIN, low=-5.12, high=5.12, rejection_window=10, rejection_ratio=0.5,
                               restart="population-best", group_size=4, **settings)


def test_population_restart_moves_a_stuck_chain_to_its_group_s_best():
    cfg = restart_config()
    x0 = jax.random.uniform(jax.random.key(4), (8, 3), minval=-5, maxval=5)
    state = anneal.init(functions.rastrigin, x0, key=jax.random.key(2), config=cfg)
    for _ in range(cfg.rejection_window):
        before = state
        state, metrics = anneal.step(state, functions.rastrigin, cfg)
    fired = np.asarray(metrics["reverted"])
    assert fired.any()
    best = np.asarray(state.best_energy).reshape(2, 4)
    for chain in np.flatnonzero(fired):
        group = chain // 4
        assert float(state.energy[chain]) == best[group].min()
        np.testing.assert_array_equal(np.asarray(state.x[chain]),
                                      np.asarray(state.best_x[group * 4 + int(np.argmin(best[group]))]))
    assert np.all(np.asarray(state.restarts) == np.asarray(before.restarts) + fired)


@pytest.mark.production_compiler
def test_population_restarts_do_not_depend_on_chunks_other_groups_or_interruption():
    x0 = jax.random.uniform(jax.random.key(4), (8, 3), minval=-5, maxval=5)
    a = anneal.run(functions.rastrigin, x0, key=11, config=restart_config())
    assert int(np.sum(np.asarray(a.state.restarts))) > 0
    b = anneal.run(functions.rastrigin, x0, key=11, config=restart_config(chunk_size=7))
    leaves_equal(a.state, b.state)
    # The first group alone, its chains' keys as in the population of two groups.
    keys = jax.random.split(jax.random.key(11), 8)[:4]
    state = anneal.init(functions.rastrigin, x0[:4], key=jax.random.key(0), config=restart_config())
    alone = driver.run(anneal, functions.rastrigin, x0[:4], key=None, config=restart_config(),
                       state=state._replace(key=keys))
    np.testing.assert_array_equal(np.asarray(alone.state.best_x), np.asarray(a.state.best_x)[:4])
    # Stopped after 40 iterations and resumed from the saved state: the same end, bit for bit.
    first = anneal.run(functions.rastrigin, x0, key=11, config=restart_config(iterations=40))
    saved = jax.device_get(first.state)
    resumed = driver.run(anneal, functions.rastrigin, x0, key=None, config=restart_config(), state=saved)
    leaves_equal(a.state, resumed.state)


def test_population_restarts_beat_independent_chains_on_rastrigin_at_equal_evaluations():
    x0 = jax.random.uniform(jax.random.key(4), (64, 6), minval=-5, maxval=5)
    settings = {"iterations": 1500, "chunk_size": 500, "rejection_window": 50, "rejection_ratio": 0.8,
                "initial_temperature": 0.1}
    alone = anneal.run(functions.rastrigin, x0, key=1, config=paper(low=-5.12, high=5.12, **settings))
    together = anneal.run(functions.rastrigin, x0, key=1, config=paper(
        low=-5.12, high=5.12, restart="population-best", group_size=16, **settings))
    assert int(np.sum(np.asarray(together.state.restarts))) > 64
    assert float(np.median(np.asarray(together.best_energy))) < 0.5 * float(np.median(np.asarray(alone.best_energy)))


@pytest.mark.parametrize(
    "settings, said",
    [
        ({"proposal": "wobble"}, "proposal names an unknown kernel 'wobble'"),
        ({"proposal": "bump:0", "table_shape": SHAPE}, "not a positive number: '0'"),
        ({"proposal": "bump:x", "table_shape": SHAPE}, "not a positive number: 'x'"),
        ({"proposal": "bump,bump", "table_shape": SHAPE}, "names kernel 'bump' twice"),
        ({"proposal": "bump:1,values"}, "leaves no probability"),
        ({"proposal": "mirror-bump", "table_shape": (6, 4), "legs": SPIDER}, "not a multiple of the 8 legs"),
        ({"proposal": "tetrapod-bump", "table_shape": SHAPE}, "needs the body's legs"),
        ({"table_shape": (0, 4)}, "two positive integers"),
        ({"step_adaptation": "fast"}, "off or one-fifth"),
        ({"step_tails": "laplace"}, "gaussian or cauchy"),
        ({"target_acceptance": 1.0}, "target_acceptance must lie in (0, 1)"),
        ({"target_acceptance": float("nan")}, "target_acceptance must be a number"),
        ({"adaptation_rate": 0.0}, "adaptation_rate must lie in (0, 1]"),
        ({"restart": "random"}, "revert or population-best"),
        ({"group_size": 0}, "group_size must be a positive integer"),
    ],
)
def test_bad_proposal_settings_are_one_sentence(settings, said):
    with pytest.raises(ValueError) as err:
        AnnealConfig(**settings)
    assert said in str(err.value) and str(err.value).endswith(".") and "\n" not in str(err.value)


def test_settings_that_do_not_fit_the_chains_are_refused_before_compiling():
    with pytest.raises(ValueError, match="groups of 3"):
        anneal.init(functions.sphere, jnp.zeros((8, 2)), key=jax.random.key(0),
                    config=AnnealConfig(restart="population-best", group_size=3))
    with pytest.raises(ValueError, match="needs the solution's table shape"):
        anneal.init(functions.sphere, jnp.zeros((8, 6)), key=jax.random.key(0), config=AnnealConfig(proposal="bump"))
    with pytest.raises(ValueError, match="does not hold the 6 coordinates"):
        anneal.init(functions.sphere, jnp.zeros((8, 6)), key=jax.random.key(0),
                    config=AnnealConfig(table_shape=(2, 4), proposal="bump"))


def test_fourier_controls_render_smooth_tables_within_the_bounds():
    space = controls.parse("fourier:3", (32, 100), 0.0, 1.0)
    assert space.shape == (32, 7) and space.dim == 224
    low, high = space.bounds()
    x = np.asarray(space.initial(jax.random.key(0), 64))
    assert np.all((x >= low) & (x <= high))
    tables = np.asarray(space.render(jnp.asarray(x)))
    assert tables.shape == (64, 32, 100) and tables.min() >= 0.0 and tables.max() <= 1.0
    np.testing.assert_allclose(np.asarray(space.render(x, np)), tables, atol=1e-5)  # numpy and jax agree
    random_tables = np.asarray(jax.random.uniform(jax.random.key(1), (64, 32, 100)))
    assert np.median(controls.smoothness(tables, np)) < 0.25 * np.median(controls.smoothness(random_tables, np))
    # One harmonic of amplitude 0.25 about 0.5: exactly a sine of the cycle.
    one = np.zeros((1, 224), np.float32)
    one[0, 0], one[0, 1 + 3] = 0.5, 0.25  # a0 and b1 of the first function
    np.testing.assert_allclose(np.asarray(space.render(jnp.asarray(one)))[0, 0],
                               0.5 + 0.25 * np.sin(2 * math.pi * np.arange(100) / 100), atol=1e-6)
    table = controls.parse("table", (32, 100), 0.0, 1.0)
    np.testing.assert_array_equal(np.asarray(table.render(jnp.asarray(random_tables.reshape(64, -1)))), random_tables)


@pytest.mark.parametrize("spec, said", [("fourier", "table, zero-mean, posture or fourier:K"), ("fourier:0", "K <= 49"),
                                        ("fourier:50", "2K + 1 <= 100"), ("sines:3", "table, zero-mean, posture or fourier:K"),
                                        ("posture", "hold a set-point angle")])
def test_bad_controls_are_one_sentence(spec, said):
    with pytest.raises(ValueError, match=said.replace("+", r"\+")):
        controls.parse(spec, (32, 100), 0.0, 1.0)


@pytest.mark.slow
def test_a_checkpoint_without_the_adapted_scales_is_one_sentence_on_resume(tmp_path, capsys):
    from spider_mjx import cli, runs

    out = tmp_path / "old"
    args = ["anneal", "--out", str(out), "--chains", "2", "--iterations", "4", "--chunk-size", "2", "--duration-s",
            "0.2", "--warmup-s", "0", "--no-progress", "--rerun", "off", "--validate-chains", "0"]
    assert cli.main(args) == 0
    state, history, _ = runs.load_checkpoint(out)  # as an annealer before per-kernel scales saved it
    runs.save_checkpoint(out, state._replace(step_scale={}, iteration=state.iteration - 2), history)
    (out / "summary.json").unlink()
    capsys.readouterr()
    assert cli.main(["anneal", "--resume", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "optimizer state had no step_scale" in err and err.count("\n") == 1
