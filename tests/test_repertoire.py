"""The repertoire: its config's checks, the choice of each cell's gait, and a smoke build that is kept and resumed."""

import json

import jax
import numpy as np
import pytest

from spider_mjx import cli, models, objective, paths, population, repertoire, steering, studies, sweep, terrain

SMALL = """
model = "pointmass"
chains_per_cell = 4
iterations = 4
turn_rates_rad_s = [-0.5, 0.0, 0.5]
speeds_bl_s = [1.0]
[[conditions]]
name = "flat"
[[conditions]]
name = "L1 amputated"
disabled_legs = ["L1"]
[[conditions]]
name = "steps"
terrain = "steps:0.01"
"""


def test_a_config_gives_every_cell_its_targets_over_the_tracking_weights():
    config = repertoire.parse(SMALL)
    cells = config.cells()
    assert [(w.target_turn_rate_rad_s, w.target_speed_bl_s) for w in cells] == [(-0.5, 1.0), (0.0, 1.0), (0.5, 1.0)]
    assert all(w.turning == 100.0 and w.pace == 30.0 and w.velocity == 0.0 and w.heading == 0.0 for w in cells)
    assert cells[0].smoothness == 100.0  # the rest is the walk preset's
    sweep = config.sweep_of(config.conditions[1])
    assert sweep.model_settings == {"disabled_legs": ("L1",)} and len(sweep.settings) == 3
    assert repertoire.parse(SMALL + "[weights]\nturning = 5.0\n").weights.turning == 5.0


@pytest.mark.parametrize("extra, message", [
    ("[annealing]\ncolour = 1\n", "colour"),
    ("[weights]\nspeed = 1.0\n", "unknown key 'speed'"),
    ("[weights]\nturning = -1.0\n", "weight turning must be a finite number >= 0"),
    ("[[conditions]]\nname = \"flat\"\n", "two conditions share a name"),
    ("[[conditions]]\nname = \"bad\"\ndisabled_legs = [\"L9\"]\n", "condition 'bad'"),
])
def test_a_bad_config_is_one_sentence(extra, message):
    with pytest.raises(ValueError, match=message):
        repertoire.parse(SMALL + extra)


@pytest.mark.parametrize("text, message", [
    ('model = "pointmass"\nturn_rates_rad_s = []\n', "'turn_rates_rad_s' must be a non-empty list"),
    ('model = "pointmass"\nspeeds_bl_s = [1.0, 1.0]\n', "'speeds_bl_s' must hold distinct finite numbers"),
    ('model = "pointmass"\nspeeds_bl_s = ["fast"]\n', "speeds_bl_s"),
    ('colour = 1\nmodel = "pointmass"\n', "unknown key 'colour' in repertoire config;"),
])
def test_bad_targets_are_one_sentence(text, message):
    with pytest.raises(ValueError, match=message):
        repertoire.parse(text)


def test_on_target_is_within_a_fifth_of_the_target_or_005_rad_s():
    assert list(repertoire.on_target([0.81, 0.79, 0.04, -0.06, -0.5], [1.0, 1.0, 0.0, 0.0, 0.5])) == [
        True, False, True, False, False]


def test_a_cell_picks_its_closest_upright_gait():
    row = lambda chain, turn, speed, upright=True: {"chain": chain, "turn_rate_rad_s": turn,
                                                    "path_speed_body_lengths_per_s": speed, "upright": upright}
    rows = [row(0, 0.9, 1.0, upright=False), row(1, 0.5, 1.0), row(2, 0.6, 2.5), row(3, 0.45, 1.2)]
    assert repertoire.pick(rows, 1.0, 1.0)["chain"] == 1  # 0 is closer but fell
    assert repertoire.pick(rows, 0.5, 1.2)["chain"] == 3


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """A smoke repertoire of two conditions x 3 cells (built once for the tests of this module)."""
    config = repertoire.parse(SMALL, smoke=True)
    out = tmp_path_factory.mktemp("repertoire") / "rep"
    return config, out, repertoire.build(config, out, progress=False, report=lambda _: None)


def test_a_smoke_repertoire_writes_every_file_and_is_kept_when_built_again(smoke):
    config, out, record = smoke
    saved = repertoire.read(out)
    assert list(saved["condition"]) == ["flat", "L1 amputated", "steps"]
    assert saved["tables"].shape == (3, 3, 32, 100)
    np.testing.assert_array_equal(saved["target_turn_rate_rad_s"], [-0.5, 0.0, 0.5])
    for key in ("turn_rate_rad_s", "path_speed_bl_s", "speed_bl_s", "lateral_drift_m", "duty_factor", "gait", "walks",
                "upright", "on_target", "chain"):
        assert saved[key].shape == (3, 3), key
    np.testing.assert_array_equal(saved["on_target"], repertoire.on_target(saved["turn_rate_rad_s"],
                                                                           saved["target_turn_rate_rad_s"]))
    # Each pick is one of its own cell's chains, and its table is that chain's best table.
    assert np.all(saved["chain"] // 2 == np.arange(3))
    best = np.load(out / "flat" / "best_controls.npz")["controls"]
    np.testing.assert_array_equal(saved["tables"][0], best[saved["chain"][0]])
    assert record["cells"] == 9 and json.loads((out / "repertoire.json").read_text())["cells"] == 9
    for name in ("repertoire.md", "repertoire.png", "repertoire.rrd"):
        assert (out / name).stat().st_size > 0
    said = []
    again = repertoire.build(config, out, progress=False, report=said.append)
    assert any("finished before, kept" in line for line in said)
    assert again["rows"] == record["rows"]
    with pytest.raises(ValueError, match="holds another repertoire"):
        repertoire.build(repertoire.parse(SMALL.replace("[-0.5, 0.0, 0.5]", "[0.0]"), smoke=True), out,
                         progress=False)


def test_the_command_refuses_a_missing_config_and_a_missing_repertoire(tmp_path, capsys):
    assert cli.main(["repertoire", str(tmp_path / "none.toml"), "--out", str(tmp_path / "r")]) == 2
    assert "repertoire config" in capsys.readouterr().err and not (tmp_path / "r").exists()
    with pytest.raises(FileNotFoundError, match="holds no repertoire.npz"):
        repertoire.read(tmp_path)


def test_the_command_line_resizes_a_repertoire_and_refuses_a_size_that_is_none(capsys):
    config = repertoire.load("experiments/repertoire_pointmass.toml", chains_per_cell=3, iterations=7)
    cells = len(config.cells())
    assert config.run.chains == 3 and config.annealing.iterations == 7 and cells == 18
    assert config.validation.validate_chains == 3  # no more validated than a cell has
    assert sweep.population(config.sweep_of(config.conditions[0])).chains == 3 * cells
    with pytest.raises(ValueError, match="`chains_per_cell` must be a positive integer, got 0"):
        repertoire.load("experiments/repertoire_pointmass.toml", chains_per_cell=0)
    assert cli.main(["repertoire", "experiments/repertoire_pointmass.toml", "--iterations", "0"]) == 2
    assert "--iterations must be a positive integer, got 0." in capsys.readouterr().err


def test_the_weights_keep_the_targets_in_their_own_columns():
    row = objective.Weights(turning=1.0, target_turn_rate_rad_s=-0.25, target_speed_bl_s=1.5).as_array()
    assert row[objective.COLUMNS.index("target_turn_rate_rad_s")] == -0.25 and row[-1] == 1.5


def test_paths_in_body_lengths_and_their_bad_specs():
    np.testing.assert_array_equal(paths.waypoints("square:10"), [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]])
    eight = paths.Polyline(paths.waypoints("figure-eight:2"))
    assert eight.length == pytest.approx(2 * 2 * np.pi * 2, rel=1e-3)  # two circles of radius 2
    assert eight.distance(np.array([[0.0, 2.0], [0.0, 4.0], [0.0, -4.0]])) == pytest.approx([2.0, 0.0, 0.0], abs=0.01)
    for spec, message in [("circle:3", "neither square:SIZE nor figure-eight:SIZE nor a CSV"),
                          ("square:-1", "needs a positive size"), ("figure-eight:x", "needs a positive size")]:
        with pytest.raises(ValueError, match=message):
            paths.waypoints(spec)


def test_a_waypoints_file_is_read_from_the_start_and_refused_when_malformed(tmp_path):
    good = tmp_path / "path.csv"
    good.write_text("x_bl,y_bl\n5,0\n5,5\n")
    np.testing.assert_array_equal(paths.waypoints(str(good)), [[0, 0], [5, 0], [5, 5]])
    for text, message in [("x,y\n1,2\n", "needs the header x_bl,y_bl"), ("x_bl,y_bl\n1,two\n", "two numbers"),
                          ("x_bl,y_bl\n", "at least one row"), ("x_bl,y_bl\n1,nan\n", "finite")]:
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        with pytest.raises(ValueError, match=message):
            paths.waypoints(str(bad))


def test_the_pursuit_follows_the_path_and_goes_fastest_straight_ahead():
    square = paths.Polyline(paths.waypoints("square:10"))
    assert square.length == 40.0
    np.testing.assert_allclose(square.at(15.0), [10.0, 5.0])
    assert square.progress(np.array([10.2, 4.0]), last=9.0, window=8.0) == pytest.approx(14.0)
    assert square.progress(np.array([0.1, 0.0]), last=30.0, window=4.0) == pytest.approx(30.0)  # never back
    turn = np.array([-0.5, 0.0, 0.0, 0.5, 0.0])
    speed = np.array([1.0, 1.0, 2.0, 1.0, -1.0])
    assert steering.pursuit_pick((0.0, 0.0, 0.0), np.array([2.0, 0.0]), turn, speed) == 2  # ahead: the fast one
    assert steering.pursuit_pick((0.0, 0.0, 0.0), np.array([1.0, 1.5]), turn, speed) == 3  # to the left
    assert steering.pursuit_pick((0.0, 0.0, 0.0), np.array([1.0, -1.5]), turn, speed) == 0


def test_a_steered_walk_writes_its_path_timeline_and_summary(smoke, tmp_path):
    _, rep, _ = smoke
    out = tmp_path / "steer"
    summary = steering.steer(rep, steering.SteerConfig("square:1", max_periods=2), out, report=lambda _: None)
    assert summary["periods"] == len(summary["picks"]) <= 2 and summary["time_s"] == summary["periods"] * 1.0  # 1-s periods
    assert 0 <= summary["mean_distance_bl"] <= summary["largest_distance_bl"]
    assert "reference_largest_distance_bl" not in summary  # the point-mass spider has no reference simulator
    for name in ("steer.json", "path.png", "timeline.png", "steer.rrd"):
        assert (out / name).stat().st_size > 0
    assert summary["sensed_conditions"] == ["flat"] * summary["periods"] and summary["condition_switches"] == 0
    lost = steering.steer(rep, steering.SteerConfig("square:1", max_periods=1), tmp_path / "lost",
                          {"disabled_legs": ("L1",)}, report=lambda _: None)
    assert lost["condition"] == "L1 amputated" and lost["sensed_conditions"] == ["L1 amputated"]
    # On steps the walk starts on the flat ground before them, so it senses flat and plays the flat set.
    stepped = steering.steer(rep, steering.SteerConfig("square:1", max_periods=1), tmp_path / "steps",
                             {"terrain": "steps:0.01"}, report=lambda _: None)
    assert stepped["condition"] == "steps" and stepped["sensed_conditions"] == ["flat"]


def test_the_state_machine_senses_the_ground_under_it_and_takes_that_conditions_set():
    flat, steps, slope = (terrain.parse(spec) for spec in ("flat", "steps:0.01", "slope:10"))
    assert steering.sense_ground(flat, np.array([1.0, 2.0]), 0.3, 0.1) == ("flat", 0.0)
    assert steering.sense_ground(steps, np.array([0.0, 0.0]), 0.0, 0.1) == ("flat", 0.0)  # before the first step
    kind, _ = steering.sense_ground(steps, np.array([0.5, 0.0]), 0.0, 0.1)
    assert kind == "steps"
    kind, along = steering.sense_ground(slope, np.array([0.3, 0.0]), 0.0, 0.1)
    assert kind == "slope" and along == pytest.approx(10.0, abs=1e-6)
    assert steering.sense_ground(slope, np.array([0.3, 0.0]), np.pi, 0.1)[1] == pytest.approx(-10.0, abs=1e-6)
    assert steering.sense_ground(slope, np.array([0.3, 0.0]), np.pi / 2, 0.1)[1] == pytest.approx(0.0, abs=1e-6)
    grounds = {0: flat, 2: steps, 3: slope, 4: terrain.parse("slope:-10")}
    assert steering.sensed_condition(grounds, 2, "flat", 0.0) == 0
    assert steering.sensed_condition(grounds, 2, "steps", 3.0) == 2
    assert steering.sensed_condition(grounds, 2, "slope", -7.0) == 4 and steering.sensed_condition(grounds, 2, "slope", 6.0) == 3
    assert steering.sensed_condition(grounds, 2, "slope", 3.0) == 0  # across a slope: nearer flat than 10 degrees
    assert steering.sensed_condition({2: steps}, 2, "flat", 0.0) == 2  # no flat set: the world's own


def test_steering_refuses_what_the_repertoire_cannot_do(smoke, tmp_path, capsys):
    _, rep, _ = smoke
    with pytest.raises(ValueError, match="no condition with terrain=slope:5; it has: 'flat', 'L1 amputated', 'steps'"):
        steering.steer(rep, steering.SteerConfig("square:1"), tmp_path / "s", {"terrain": "slope:5"})
    with pytest.raises(ValueError, match="needs a turn rate of .* rad/s at the slowest gait's speed"):
        steering.steer(rep, steering.SteerConfig("figure-eight:0.01"), tmp_path / "s")
    out = tmp_path / "cli"
    assert cli.main(["steer", str(rep), "--path", "circle:3", "--out", str(out)]) == 2
    assert "--path 'circle:3' is neither" in capsys.readouterr().err and not out.exists()
    assert cli.main(["steer", str(tmp_path), "--path", "square:3", "--out", str(out)]) == 2
    assert "holds no repertoire.npz" in capsys.readouterr().err and not out.exists()
    assert cli.main(["steer", str(rep), "--path", "square:3", "--mp4", str(tmp_path / "walk.avi"), "--out",
                     str(out)]) == 2
    assert "--mp4 must name a .mp4 file" in capsys.readouterr().err and not out.exists()
    with pytest.raises(ValueError, match="`lookahead_bl` must be a positive number"):
        steering.SteerConfig("square:1", lookahead_bl=0.0)


def test_a_damaged_body_starts_from_the_repertoire_gait_that_suits_it_best(smoke):
    config, rep, _ = smoke
    model = config.model_of(config.conditions[1])  # L1 amputated
    weights = objective.Weights(velocity=1.0)
    chains = population.anneal_population(model, weights, 4, controls="table")
    started, pick = repertoire.warm_start(chains, rep)
    saved = repertoire.read(rep)
    tables = saved["tables"].reshape(9, 32, 100)
    speeds = np.asarray(model.evaluate(tables)["forward_velocity"])
    assert pick["evaluations"] == 9 and pick["speed_bl_s"] == pytest.approx(speeds.max() / model.body_length_m)
    best = int(np.argmax(speeds))  # velocity alone: the lowest energy is the fastest
    assert (pick["condition"], pick["cell"]) == (str(saved["condition"][best // 3]), best % 3)
    np.testing.assert_array_equal(started.initial, np.repeat(tables[best].reshape(1, -1), 4, axis=0))
    assert started.init_from == str(rep)
    rigid = population.anneal_population(models.load("rigid", backend="mujoco"), weights, 4)
    with pytest.raises(ValueError, match="do not start chains that search"):
        repertoire.warm_start(rigid, rep)


def test_the_repertoire_arm_of_a_damage_study_starts_from_the_pick(smoke, tmp_path):
    _, rep, _ = smoke
    config = studies.parse(STUDY_DAMAGE + f'repertoire = "{rep}"\n[[cases]]\ndisabled_legs = ["L1"]\n', smoke=True)
    study = studies.Study(config, tmp_path / "study", progress=False, report=lambda _: None)
    result = study.run("case0-repertoire", config.cases[0], from_repertoire=True)
    assert result["init_from"] == str(rep) and result["repertoire_pick"]["evaluations"] == 9
    assert result["budgets"][0]["iteration"] == 0 and len(result["budgets"]) == 3  # the start, then each budget


@pytest.mark.slow
def test_a_damage_study_with_a_repertoire_runs_a_third_arm_and_counts_its_pick(smoke, tmp_path):
    _, rep, _ = smoke
    text = (STUDY_DAMAGE + f'repertoire = "{rep}"\n[[cases]]\nname = "L1 amputated"\ndisabled_legs = ["L1"]\n')
    record = studies.run_study(studies.parse(text, smoke=True), tmp_path / "study", progress=False,
                               report=lambda _: None)
    names = [r["name"] for r in record["runs"]]
    assert names == ["intact", "case0-scratch", "case0-warm", "case0-repertoire"]
    row, picked = record["rows"][0], record["runs"][3]
    assert picked["repertoire_pick"]["evaluations"] == 9 and row["repertoire_pick"].endswith(
        f"cell {picked['repertoire_pick']['cell']}")
    assert row["repertoire_start_speed_body_lengths_per_s"] == picked["budgets"][0]["validated_speed_body_lengths_per_s"]
    with pytest.raises(ValueError, match="holds no repertoire.npz"):
        studies.parse(STUDY_DAMAGE + f'repertoire = "{tmp_path}"\n[[cases]]\ndisabled_legs = ["L1"]\n')
    with pytest.raises(ValueError, match="starts a damage study's third arm"):
        studies.parse(STUDY_DAMAGE.replace('"damage"', '"terrain"') + f'repertoire = "{rep}"\n'
                      '[[cases]]\nterrain = "slope:5"\n')


STUDY_DAMAGE = """
study = "damage"
model = "pointmass"
chains = 4
iterations = 4
controls = "table"
"""


@pytest.mark.parametrize("name", ["pointmass", "rigid"])
def test_a_sequenced_model_plays_its_tables_one_after_another_with_the_phase_kept(name):
    kw = {"backend": "mujoco"} if name == "rigid" else {}
    model = models.load(name, settle_s=0.2, warmup_s=0.0, duration_s=2.0, **kw)  # two 1-s periods
    table = model.stepping_gaits(jax.random.key(0), 1)[0]
    two = model.sequenced(2)
    assert two.control_shape == (model.control_shape[0], 2 * model.control_shape[1])
    assert two.period_ticks == 2 * model.period_ticks and two.config.warmup_s == 0.0
    same = two.trajectory(np.concatenate([table, table], axis=-1))
    np.testing.assert_allclose(same.body_position_m, model.trajectory(table).body_position_m, atol=1e-6)
    other = model.stepping_gaits(jax.random.key(1), 1)[0]
    switched = two.trajectory(np.concatenate([table, other], axis=-1)).body_position_m
    first = model.config.settle_ticks + model.period_ticks  # the first period's ticks are the same gait's
    np.testing.assert_allclose(switched[:first], same.body_position_m[:first], atol=1e-6)
    assert np.abs(switched[-1] - same.body_position_m[-1]).max() > 1e-4  # the second period plays the other


@pytest.mark.parametrize("name, backend", [("pointmass", None), ("rigid", "mujoco"),
                                           pytest.param("rigid", "mjx", marks=pytest.mark.slow)])
def test_a_walk_continued_part_by_part_is_the_replay_of_the_table_its_parts_read(name, backend):
    """Steering's walk: each part simulated from the state the last one left, its ticks read from its own table, is
    the one replay of a table made of those ticks (to float32 rounding: two compiled programs; MuJoCo C bit for bit),
    and only the part's ticks are returned."""
    model = models.load(name, settle_s=0.2, warmup_s=0.0, duration_s=1.0, **({"backend": backend} if backend else {}))
    one, other = model.stepping_gaits(jax.random.key(0), 2)
    ticks = model.config.simulated_ticks
    cut = model.config.settle_ticks + model.period_ticks // 2  # half-way through the first period
    first, state = model.continued(other, cut)
    second, state = model.continued(one, ticks - cut, state)
    assert state.tick == ticks and len(first.time_s) == cut and len(second.time_s) == ticks - cut
    half = model.control_shape[1] // 2  # the values of the first half-period (and the settle's first column)
    mixed = np.concatenate([other[..., :half], one[..., half:]], axis=-1)
    whole = model.trajectory(mixed)
    walked = models.Trajectory.joined([first, second])
    np.testing.assert_array_equal(walked.time_s, whole.time_s)
    np.testing.assert_allclose(walked.body_position_m, whole.body_position_m, rtol=0, atol=1e-5)
    np.testing.assert_allclose(walked.points_m, whole.points_m, rtol=0, atol=1e-5)
    assert np.abs(walked.body_position_m - model.trajectory(one).body_position_m).max() > 1e-4  # the parts differ
