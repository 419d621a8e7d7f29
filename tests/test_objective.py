import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spider_mjx import models, objective
from spider_mjx.objective import Weights

SCALES = {"energy": 10.0, "forward_velocity": 0.1, "smoothness": 32.0, "lateral_drift": 0.1, "heading_change": 1.0,
          "steadiness": 0.1, "righting_time": 2.0}


def terms(**kw):
    base = {"energy": 5.0, "forward_velocity": 0.2, "smoothness": 16.0, "lateral_drift": -0.05, "heading_change": -0.4,
            "fallen": 1.0, "steadiness": 0.02, "righting_time": 0.5, "upright_after": 0.75,
            "highest_up": 1.0, "airborne_fraction": 0.125, "duty_factor": 0.3, "turn_rate": -0.2, "path_speed": 0.25}
    base.update(kw)
    return {k: jnp.asarray([v], jnp.float32) for k, v in base.items()}


def test_each_term_scaled_and_signed():
    cases = {
        Weights(energy=1.0, velocity=0.0): 0.5,
        Weights(velocity=1.0): -2.0,  # faster forward motion lowers E
        Weights(velocity=0.0, smoothness=2.0): 1.0,
        Weights(velocity=0.0, lateral=1.0): 0.5,  # |drift|, either side
        Weights(velocity=0.0, heading=2.0): 0.8,  # |turn|, either way
        Weights(velocity=0.0, upright=10.0): 10.0,  # a fixed penalty for a fall
        Weights(velocity=0.0, steadiness=1.0): 0.2,
        Weights(velocity=0.0, righting=2.0): 1.0,  # 2 (0.5 s / 2 s + 1 - 0.75): sooner and upright for longer
        Weights(velocity=0.0, flight=4.0): 0.5,  # the share of ticks with no foot down
        Weights(velocity=0.0, support=2.0): 0.4,  # 2 (0.5 - 0.3): the duty factor 0.2 short of a walk's
        Weights(velocity=0.0, turning=2.0, target_turn_rate_rad_s=0.3): 1.0,  # 2 |-0.2 - 0.3| rad/s
        Weights(velocity=0.0, turning=1.0): 0.2,  # the target 0: any turn either way
        Weights(velocity=0.0, pace=1.0, target_speed_bl_s=-1.0): 3.5,  # |0.25 / 0.1 - (-1)| BL/s
        Weights(velocity=0.0, pace=1.0, target_speed_bl_s=2.5): 0.0,  # on target
    }
    for w, expected in cases.items():
        e = objective.combine(terms(), w.as_array()[None], SCALES)
        np.testing.assert_allclose(np.asarray(e), [expected], rtol=1e-6)


def test_faster_is_lower_with_nonnegative_weights():
    w = Weights(energy=1.0, velocity=10.0, smoothness=100.0).as_array()[None]
    slow = objective.combine(terms(forward_velocity=0.1), w, SCALES)
    fast = objective.combine(terms(forward_velocity=0.3), w, SCALES)
    assert float(fast[0]) < float(slow[0])


def test_zero_weight_ignores_a_nan_term():
    e = objective.combine(terms(smoothness=float("nan")), Weights(velocity=1.0).as_array()[None], SCALES)
    assert np.isfinite(np.asarray(e)).all()


def test_paper_best_preset_ratios():
    w = models.presets("pointmass")["paper-best"]
    assert w.smoothness == 10 * w.velocity and w.velocity == 10 * w.energy


def test_weight_matrix_blocks():
    m = objective.weight_matrix([Weights(velocity=1.0), Weights(energy=1.0, velocity=2.0)], 6)
    assert m.shape == (6, len(objective.COLUMNS))
    np.testing.assert_array_equal(m[:3, 1], 1.0)
    np.testing.assert_array_equal(m[3:, 1], 2.0)
    with pytest.raises(ValueError, match="evenly"):
        objective.weight_matrix([Weights(), Weights(energy=1.0)], 5)


def test_old_runs_weights_gain_zero_columns():
    old = [[1.0, 10.0, 100.0, 0.0]]  # config.json of a run made before heading, upright and steadiness
    np.testing.assert_array_equal(objective.padded(old), [[1.0, 10.0, 100.0] + [0.0] * (len(objective.COLUMNS) - 3)])
    assert Weights(velocity=1.0, heading=3.0, upright=10.0, steadiness=1.0).label() == "V1 H3 U10 D1"
    assert Weights(velocity=1.0, flight=30.0, support=10.0).label() == "V1 F30 G10"
    eight = [[1.0, 10.0, 100.0, 10.0, 100.0, 0.0, 10.0, 0.0]]  # a run made before flight and support
    np.testing.assert_array_equal(objective.padded(eight)[0, 8:], [0.0] * 6)  # no flight, support, tracking, targets
    assert Weights(velocity=1.0, turning=2.0, target_turn_rate_rad_s=-0.5).label() == "V1 T2 @ -0.5 rad/s"
    assert Weights(turning=1.0, pace=1.0, target_speed_bl_s=2.0).label() == "V1 T1 P1 @ 0 rad/s 2 BL/s"
    assert Weights(velocity=1.0, target_speed_bl_s=2.0).label() == "V1"  # a target without its weight does nothing


def test_the_tracking_terms_are_least_on_their_targets_and_need_every_column():
    speeds = jnp.linspace(-0.4, 0.4, 81)  # m/s, SCALES: 0.1 m per body length
    rates = jnp.linspace(-1.0, 1.0, 81)
    batch = {k: jnp.broadcast_to(v, (81,)) for k, v in terms().items()}
    w = np.repeat(Weights(velocity=0.0, turning=1.0, pace=1.0, target_turn_rate_rad_s=0.5,
                          target_speed_bl_s=-2.0).as_array()[None], 81, axis=0)
    by_speed = objective.combine({**batch, "path_speed": speeds, "turn_rate": jnp.full(81, 0.5)}, w, SCALES)
    by_rate = objective.combine({**batch, "path_speed": jnp.full(81, -0.2), "turn_rate": rates}, w, SCALES)
    assert float(speeds[int(jnp.argmin(by_speed))]) == pytest.approx(-0.2)
    assert float(rates[int(jnp.argmin(by_rate))]) == pytest.approx(0.5)
    assert float(jnp.min(by_speed)) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="one column per objective weight and target"):
        objective.combine(terms(), Weights(velocity=1.0).as_array()[None, : len(objective.TERMS)], SCALES)


def test_flight_and_support_rank_a_walk_above_an_equally_fast_hop():
    w = Weights(velocity=10.0, flight=100.0, support=40.0).as_array()[None]
    hop = objective.combine(terms(airborne_fraction=0.15, duty_factor=0.25), w, SCALES)
    walk = objective.combine(terms(airborne_fraction=0.0, duty_factor=0.6), w, SCALES)
    slower_walk = objective.combine(terms(forward_velocity=0.15, airborne_fraction=0.0, duty_factor=0.6), w, SCALES)
    assert float(walk[0]) < float(slower_walk[0]) < float(hop[0])
    # Above a walk's duty factor more support buys nothing: only speed ranks walks.
    planted = objective.combine(terms(airborne_fraction=0.0, duty_factor=0.9), w, SCALES)
    assert float(planted[0]) == pytest.approx(float(walk[0]))


@pytest.mark.parametrize("kw", [{"energy": -1.0}, {"velocity": float("nan")}, {"lateral": float("inf")},
                                {"heading": -0.5}, {"steadiness": float("nan")}, {"flight": -1.0},
                                {"support": float("inf")}, {"turning": -1.0}, {"pace": float("nan")},
                                {"target_turn_rate_rad_s": float("nan")}, {"target_speed_bl_s": float("inf")},
                                {"velocity": 0.0}])
def test_bad_weights_refused(kw):
    with pytest.raises(ValueError):
        Weights(**kw)


@pytest.mark.production_compiler
def test_micro_batches_give_the_whole_population_s_energies():
    model = models.load("pointmass", duration_s=0.2, warmup_s=0.0)
    x = jax.random.uniform(jax.random.key(0), (8, 3200))
    w = objective.weight_matrix(objective.Weights(energy=1.0, velocity=10.0), 8)
    whole, terms_whole = jax.jit(objective.energy_function(model))(x, w)
    split, terms_split = jax.jit(objective.energy_function(model, micro_batch=2))(x, w)
    # Same candidates in the same order; only float32 rounding of the batched physics differs.
    np.testing.assert_allclose(np.asarray(split), np.asarray(whole), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(terms_split["smoothness"]), np.asarray(terms_whole["smoothness"]))
    with pytest.raises(ValueError, match="micro-batches of 3"):
        jax.jit(objective.energy_function(model, micro_batch=3))(x, w)


def test_a_body_that_never_rights_is_ranked_by_how_close_it_came():
    w = Weights(velocity=0.0, righting=1.0).as_array()[None]
    never = dict(righting_time=2.0, upright_after=0.0)  # the whole window (SCALES: 2 s) on its back
    on_back = objective.combine(terms(**never, highest_up=-1.0), w, SCALES)
    half_way = objective.combine(terms(**never, highest_up=0.2), w, SCALES)
    righted = objective.combine(terms(righting_time=1.0, upright_after=1.0, highest_up=0.9), w, SCALES)
    np.testing.assert_allclose([float(on_back[0]), float(half_way[0]), float(righted[0])], [3.0, 2.2, 0.5], rtol=1e-6)
