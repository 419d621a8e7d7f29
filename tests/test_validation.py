"""The terms against exploits (heading, falling, uneven strides), the scored window of whole periods, and validation."""

import json

import numpy as np
import pytest

from conftest import table_from_angles, tetrapod_angles
from spider_mjx import cli, gait, models, objective, runs, validation
from spider_mjx.models import contract, rigid
from spider_mjx.legs import SPIDER


def records(forward_per_tick, quat=None, ticks=300):
    """Per-tick records of a constructed rigid-spider run: the body at x, level unless ``quat`` says otherwise."""
    body = np.zeros((ticks, 3))
    body[:, 0], body[:, 2] = forward_per_tick, 0.11
    quat = np.tile([1.0, 0, 0, 0], (ticks, 1)) if quat is None else quat
    return {"body": body, "quat": quat, "foot_z": np.zeros((ticks, 8)), "work": np.zeros(ticks)}


@pytest.fixture(scope="module")
def rigid_window():
    """A 3-period window straight after the start (no settle, no warm-up)."""
    return models.load("rigid", backend="mujoco", settle_s=0.0, warmup_s=0.0, duration_s=3.0)


def terms_of(model, recs):
    return rigid.terms_from_records(recs, np.zeros(model.control_shape), model.layout, model.config, np)


def test_up_axis_of_level_tilted_and_flipped_bodies():
    half = np.sqrt(0.5)
    quats = np.array([[1, 0, 0, 0], [half, half, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [half, 0, 0, half]])
    np.testing.assert_allclose(contract.up_component(quats), [1, 0, -1, -1, 1], atol=1e-12)


def test_a_body_that_flips_is_scored_as_fallen(rigid_window):
    walking = np.linspace(0.0, 0.3, 300)
    level = terms_of(rigid_window, records(walking))
    flip = np.tile([1.0, 0, 0, 0], (300, 1))
    flip[200:] = [0, 1, 0, 0]  # upside down for the last period
    flipped = terms_of(rigid_window, records(walking, flip))
    assert level["lowest_up"] == pytest.approx(1.0) and level["fallen"] == 0.0
    assert flipped["lowest_up"] == pytest.approx(-1.0) and flipped["fallen"] == 1.0
    # The same distance, so the fall alone costs the upright weight.
    w = np.zeros((1, len(objective.COLUMNS)), np.float32)
    w[0, objective.TERMS.index("velocity")], w[0, objective.TERMS.index("upright")] = 1.0, 10.0
    e = [float(objective.combine({k: np.atleast_1d(v) for k, v in t.items()}, w, rigid_window.term_scales)[0])
         for t in (level, flipped)]
    assert e[1] - e[0] == pytest.approx(10.0, rel=1e-6)


def test_a_surge_and_stall_is_less_steady_than_walking_every_period(rigid_window):
    t = np.arange(300)
    steady = terms_of(rigid_window, records(0.001 * (t + 1)))  # 0.1 m every period
    surge = terms_of(rigid_window, records(np.minimum(0.003 * (t + 1), 0.3)))  # 0.3 m in the first, then none
    assert steady["forward_velocity"] == pytest.approx(surge["forward_velocity"])
    assert steady["steadiness"] == pytest.approx(0.0, abs=1e-9)
    assert surge["steadiness"] == pytest.approx(np.std([0.3, 0.0, 0.0]))


def test_the_point_mass_spread_is_that_of_its_trajectory():
    model = models.load("pointmass", warmup_s=1.0, duration_s=3.0)
    rng = np.random.default_rng(0)
    table = rng.uniform(0, 1, model.control_shape).astype(np.float32)
    terms = model.evaluate(table[None])
    trajectory = model.trajectory(table)
    forward = trajectory.body_position_m[:, 0]
    start = forward[model.config.lead_ticks - 1]
    expected = contract.period_spread(forward[trajectory.scored], np.asarray(start), 3, model.period_ticks)
    assert float(terms["steadiness"][0]) == pytest.approx(float(expected), abs=2e-5)
    assert float(terms["fallen"][0]) == 0.0 and float(terms["lowest_up"][0]) == 1.0


def spinning_table():
    """Left legs walk forward, right legs backward: the rigid spider turns on the spot."""
    forward, backward = rigid.alternating_gait(1.0), rigid.alternating_gait(-1.0)
    rows = np.array([SPIDER.is_left(leg) for leg in range(8) for _ in range(2)])
    return np.where(rows[:, None], forward, backward).astype(np.float32)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_path_speed_and_turn_rate_of_a_body_driven_round_a_circle(rigid_window, direction):
    """0.1 m/s along a circle of radius 0.2 m (0.5 rad/s to the left), facing the way it goes or walking backwards:
    the path speed is the speed along the arc (its sign the way the body faces), the forward velocity the chord's."""
    ticks, dt, radius, rate = 300, 0.01, 0.2, 0.5
    t = dt * np.arange(1, ticks + 1)
    start = np.asarray(rigid_window.layout.start[:3])
    # Facing rate * t; walking backwards it moves against the way it faces.
    arc = direction * radius * np.stack([np.sin(rate * t), 1 - np.cos(rate * t)], axis=-1)
    body = np.concatenate([arc + start[:2], np.full((ticks, 1), 0.11)], axis=-1)
    recs = {"body": body, "quat": contract.yaw_quaternion(rate * t),
            "foot_z": np.zeros((ticks, 8)), "work": np.zeros(ticks)}
    terms = terms_of(rigid_window, recs)
    assert terms["turn_rate"] == pytest.approx(rate, rel=1e-3)
    assert terms["path_speed"] == pytest.approx(direction * radius * rate, rel=1e-3)
    chord = 2 * radius * np.sin(rate * 3.0 / 2) / 3.0  # the start heading's share of the displacement over 3 s
    assert abs(terms["forward_velocity"]) < 0.8 * radius * rate and abs(terms["forward_velocity"]) < chord


def test_a_spinning_table_turns_and_pays_the_heading_weight(rigid_c):
    tables = np.stack([rigid.alternating_gait(), spinning_table()])
    terms = {k: np.asarray(v) for k, v in rigid_c.evaluate(tables).items()}
    turn = np.abs(terms["heading_change"])
    assert turn[1] > 1.0 and turn[1] > 5 * turn[0]
    assert abs(terms["forward_velocity"][1]) < 0.5 * terms["forward_velocity"][0]
    with_heading = objective.weight_matrix(objective.Weights(velocity=1.0, heading=3.0), 2)
    without = objective.weight_matrix(objective.Weights(velocity=1.0), 2)
    gap = objective.combine(terms, with_heading, rigid_c.term_scales) - objective.combine(terms, without,
                                                                                          rigid_c.term_scales)
    np.testing.assert_allclose(gap, 3.0 * turn, rtol=1e-5)


def test_speed_over_whole_periods_does_not_depend_on_where_the_window_starts():
    model = models.load("pointmass", warmup_s=1.0, duration_s=2.0)
    table = table_from_angles(model, tetrapod_angles(model))
    speeds = [float(models.variant(model, warmup_s=w).evaluate(table[None])["forward_velocity"][0]) for w in (1, 2, 3)]
    assert speeds[0] > 0.05  # it walks
    np.testing.assert_allclose(speeds, speeds[0], rtol=1e-3)


def test_a_perturbed_start_is_the_start_turned_raised_or_shifted(rigid_c):
    table = rigid.alternating_gait()[None]
    nominal = rigid_c.evaluate(table)
    raised = models.variant(rigid_c, start_raise_m=0.005)
    turned = models.variant(rigid_c, start_heading_rad=0.1)
    assert raised.initial_state()[1 + 2] == pytest.approx(rigid_c.initial_state()[1 + 2] + 0.005)
    # Turning the start turns the frame of forward and lateral with it: the same walk on flat ground.
    np.testing.assert_allclose(turned.evaluate(table)["forward_velocity"], nominal["forward_velocity"], rtol=0.05)
    with pytest.raises(ValueError, match="phase_offset_s"):
        models.variant(rigid_c, phase_offset_s=0.005)


def row(chain, speed, straight, upright=True):
    return {"chain": chain, "speed_body_lengths_per_s": speed, "straight": straight, "upright": upright}


def test_the_best_validated_chain_is_the_fastest_straight_one():
    assert validation.best_of([row(0, 3.0, False), row(1, 2.0, True), row(2, 1.0, True)])["chain"] == 1
    assert validation.best_of([row(0, 3.0, False, False), row(1, 2.0, False)])["chain"] == 1
    assert validation.best_of([row(0, 3.0, False, False), row(1, 2.0, False, False)])["chain"] == 0
    assert validation.best_chains([5.0, 1.0, 3.0, 0.0, 2.0, 9.0], [np.arange(3), np.arange(3, 6)], 2) == [1, 2, 3, 4]


def test_validation_reports_each_start_and_the_worst(pointmass):
    tables = np.stack([table_from_angles(pointmass, tetrapod_angles(pointmass, d)) for d in (1.0, -1.0)])
    config = validation.ValidationConfig(validate_s=4.0)
    validated = validation.validate(pointmass, tables, [3, 7], ["a", "b"], config)
    assert validated["seconds"] == 4.0 and [c["chain"] for c in validated["chains"]] == [3, 7]
    for chain in validated["chains"]:
        speeds = [s["speed_body_lengths_per_s"] for s in chain["starts"].values()]
        assert chain["worst"]["speed_body_lengths_per_s"] == pytest.approx(min(speeds))
        assert chain["speed_body_lengths_per_s"] == chain["starts"]["nominal"]["speed_body_lengths_per_s"]
    forward, backward = validated["chains"]
    assert forward["speed_body_lengths_per_s"] > 0.5 and forward["straight"] and forward["upright"]
    assert backward["speed_body_lengths_per_s"] < 0 and not backward["straight"]
    assert validated["best_chain"] == 3 and validated["gait"] == forward["gait"]
    # Flight and support are those of the chain's own feet over the validation (one simulator here).
    record = models.variant(pointmass, duration_s=4.0).trajectory(tables[0])
    contact = record.foot_contact[record.scored]
    assert forward["flight_fraction"] == pytest.approx(np.mean(~contact.any(axis=1)), abs=1e-6)
    assert forward["duty_factor"] == pytest.approx(contact.mean(), abs=1e-6)
    assert forward["walks"] == gait.walks(forward["gait"], forward["flight_fraction"], forward["duty_factor"])
    json.dumps(validated)  # the summary's validation object is plain JSON


@pytest.mark.parametrize("args, message", [
    (["--validate-s", "0"], "--validate-s must be a positive"),
    (["--validate-s", "-3"], "--validate-s must be a positive"),
    (["--validate-s", "nan"], "--validate-s must be a positive"),
    (["--validate-chains", "5"], "--validate-chains 5 is more than the 4 chains"),
    (["--validate-chains", "-1"], "--validate-chains must be an integer >= 0"),
    (["--straight-rad", "0"], "--straight-rad must be a positive"),
    (["--settle-s", "25"], "longer than --validate-s 20"),
    (["--warmup-s", "-1"], "--warmup-s must be a number of seconds >= 0"),
])
def test_bad_validation_settings_are_one_sentence(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert cli.main(["anneal", "--out", str(out), "--chains", "4", "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_run_of_an_earlier_objective_replays_and_validates_but_does_not_resume(tmp_path, capsys):
    out = tmp_path / "old"
    args = ["anneal", "--out", str(out), "--chains", "2", "--iterations", "4", "--chunk-size", "2", "--duration-s",
            "0.2", "--warmup-s", "0", "--no-progress", "--rerun", "off", "--validate-chains", "0"]
    assert cli.main(args) == 0
    # What a run made before the warm-up and the three new terms looks like: four weights, no warmup_s, old terms.
    config = json.loads((out / "config.json").read_text())
    del config["model_config"]["warmup_s"]
    config["chain_weights"] = [w[:4] for w in config["chain_weights"]]
    (out / "config.json").write_text(json.dumps(config))
    state, history, _ = runs.load_checkpoint(out)
    old_terms = lambda aux: {k: v for k, v in aux.items() if k not in ("lowest_up", "fallen", "steadiness")}
    state = state._replace(aux=old_terms(state.aux), previous_aux=old_terms(state.previous_aux),
                           best_aux=old_terms(state.best_aux), iteration=state.iteration - 2)
    runs.save_checkpoint(out, state, history)
    (out / "summary.json").unlink()
    capsys.readouterr()
    assert cli.main(["anneal", "--resume", str(out), "--no-progress"]) == 2
    assert "earlier spider_mjx" in capsys.readouterr().err
    assert cli.main(["replay", str(out), "--rerun", "off"]) == 0
    assert "0 s warm-up" in capsys.readouterr().out
    assert cli.main(["replay", str(out), "--validate", "--validate-s", "1", "--no-validate-perturbed"]) == 0
    assert len(json.loads((out / "validation.json").read_text())["chains"]) == 2
