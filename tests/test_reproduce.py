"""spider-mjx reproduce: entries run in order into one directory, go on where they stopped, and refuse what is not
theirs; the tables of a run come from its files."""

import json

import pytest

from spider_mjx import cli, reproduce, result_tables

TINY_RUN = ("spider-mjx anneal --chains 2 --iterations 2 --chunk-size 2 --duration-s 0.2 --warmup-s 0 --settle-s 0.1 "
            "--validate-chains 1 --validate-s 0.3 --rerun off --no-progress --out {out}")
CATALOGUE = f'''
[[entry]]
name = "tiny"
document = "docs/results.md"
section = "The main job"
cpu = [{{ out = "run", run = "{TINY_RUN}", resume = "spider-mjx anneal --resume {{out}}" }}]

[[entry]]
name = "note"
document = "docs/results.md"
section = "The main job"
needs = ["tiny"]
cpu = [{{ out = "note.md", run = "python -c \\"import pathlib, sys; pathlib.Path(sys.argv[1]).write_text('read ' + sys.argv[2])\\" {{out}} {{entry:tiny}}/run" }}]
'''


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """A two-entry catalogue run once at the CPU scale, and its output directory."""
    folder = tmp_path_factory.mktemp("reproduce")
    catalogue = folder / "catalogue.toml"
    catalogue.write_text(CATALOGUE)
    out = folder / "out"
    said = []
    state = reproduce.run(catalogue, "cpu", out, report=said.append)
    return catalogue, out, state, said


def test_every_entry_runs_in_order_and_says_where_and_on_what(reproduced):
    catalogue, out, state, said = reproduced
    assert [e for e in state["entries"]] == ["tiny", "note"]
    assert all(r["status"] == "done" for r in state["entries"].values())
    step = state["entries"]["tiny"]["steps"]["run"]
    assert step["wall_s"] > 0 and "cores" in step["device"] and step["finished"]
    assert said[0].startswith("[1/2] tiny: spider-mjx anneal --chains 2")
    assert (out / "note" / "note.md").read_text() == f"read {out / 'tiny' / 'run'}"
    saved = json.loads((out / reproduce.STATE).read_text())
    assert saved == state and saved["scale"] == "cpu" and len(saved["source"]) == 16
    summary = (out / reproduce.SUMMARY).read_text()
    assert "| tiny | done | 1/1 |" in summary and "| note | done | 1/1 |" in summary


def test_an_entrys_tables_are_made_from_its_files(reproduced):
    _, out, _, _ = reproduced
    summary = json.loads((out / "tiny" / "run" / "summary.json").read_text())
    tables = (out / "tiny" / "tables.md").read_text()
    row = result_tables.run_row(summary)
    assert row["evaluations"] == summary["evaluations"] and row["best_energy"] == summary["best_energy"]
    assert f"| {summary['best_energy']:.2f} |" in tables and "validated BL/s" in tables
    assert tables == result_tables.entry_tables(out / "tiny", reproduce.read_catalogue(reproduced[0])[0].cpu)


def test_a_second_call_goes_on_where_the_first_stopped(reproduced):
    catalogue, out, _, _ = reproduced
    said = []
    state = reproduce.run(catalogue, "cpu", out, report=said.append)  # nothing left to do: no process starts
    assert said == ["[1/2] tiny: done before", "[2/2] note: done before"]
    assert state["entries"]["tiny"]["status"] == "done"


def test_another_scale_or_other_code_is_refused_unless_overwrite(reproduced, tmp_path):
    catalogue, out, _, _ = reproduced
    with pytest.raises(ValueError, match="holds the cpu scale of commit .* not the gpu scale"):
        reproduce.run(catalogue, "gpu", out)
    changed = tmp_path / "changed.toml"
    changed.write_text(catalogue.read_text().replace("--iterations 2", "--iterations 3"))
    with pytest.raises(ValueError, match=r"source .*`overwrite` to start it again"):
        reproduce.run(changed, "cpu", out)
    other = tmp_path / "other"
    other.mkdir()
    (other / "x").write_text("")
    with pytest.raises(ValueError, match="not empty and holds no reproduction"):
        reproduce.run(catalogue, "cpu", other)


def test_unknown_entries_and_missing_needs_are_one_sentence(reproduced, tmp_path, capsys):
    catalogue = reproduced[0]
    assert cli.main(["reproduce", "--catalogue", str(catalogue), "--only", "nosuch", "--out", str(tmp_path / "o")]) == 2
    assert "error: --only names no entry 'nosuch'; the entries are tiny, note." in capsys.readouterr().err
    assert cli.main(["reproduce", "--catalogue", str(catalogue), "--only", "note", "--out", str(tmp_path / "n")]) == 2
    assert "entry 'note' reads what entry 'tiny' makes" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "n").exists()
    assert cli.main(["reproduce", "--catalogue", str(tmp_path / "none.toml"), "--out", str(tmp_path / "m")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_stopped_step_stops_the_reproduction_with_its_state_saved(tmp_path, capsys):
    catalogue = tmp_path / "stop.toml"
    catalogue.write_text('''
[[entry]]
name = "stops"
document = "docs/results.md"
section = "The main job"
cpu = [{ out = "x", run = "python -c 'raise SystemExit(130)'" }]
''')
    code = cli.main(["reproduce", "--catalogue", str(catalogue), "--out", str(tmp_path / "out")])
    assert code == 130 and "the same command goes on from there" in capsys.readouterr().err
    state = json.loads((tmp_path / "out" / reproduce.STATE).read_text())
    assert state["entries"]["stops"]["status"] == "interrupted"


def test_a_cut_off_step_goes_on_as_its_resume_says(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text("{}")
    step = reproduce.Step("run", "spider-mjx sweep x.toml --out {out}", "spider-mjx anneal --resume {out} --no-progress")
    assert reproduce.continued(step, tmp_path, tmp_path)[3:] == ["anneal", "--resume", str(run_dir), "--no-progress"]
    study = reproduce.Step("run", "spider-mjx study s.toml --out {out}", "again")
    assert reproduce.continued(study, tmp_path, tmp_path)[3:5] == ["study", "s.toml"] and run_dir.exists()
    (run_dir / "config.json").unlink()  # cut off before the run wrote its config: it starts again
    assert reproduce.continued(step, tmp_path, tmp_path)[3:5] == ["sweep", "x.toml"] and not run_dir.exists()
    (tmp_path / "note.md").write_text("half")
    other = reproduce.Step("note.md", "python experiments/x.py --out {out}")
    assert reproduce.continued(other, tmp_path, tmp_path)[1:] == ["experiments/x.py", "--out", str(tmp_path / "note.md")]
    assert not (tmp_path / "note.md").exists()


def test_tables_of_a_sweep_and_an_optimizer_comparison(tmp_path):
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "sweep.csv").write_text("setting,best_E,speed_body_lengths_per_s,validated_gait,"
                                                  "validated_walks\nwalk,-2.5,1.25,wave,True\n")
    (tmp_path / "cmp").mkdir()
    (tmp_path / "cmp" / "final.csv").write_text("method,budget,replica,wall_time_s,best_E,best_validated_speed\n"
                                                "sa,100,0,10,-3,4\nsa,100,1,12,-5,2\n")
    sweep = result_tables.step_table(tmp_path / "sweep")
    assert sweep.splitlines()[2] == "| walk | -2.50 | 1.25 | wave | yes |"
    comparison = result_tables.step_table(tmp_path / "cmp")
    assert comparison.splitlines()[2] == "| sa | 100 | 2 | -4.00 | 3.00 | 11 |"  # medians over the replicas
    assert result_tables.step_table(tmp_path / "nothing") == "(nothing holds no table.)"
