"""The benchmark command runs every row (tiny sizes; nothing about speed is asserted)."""

import json

import pytest

from spider_mjx import cli


@pytest.mark.slow
def test_bench_smoke_runs_every_row(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--smoke", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    names = {row["row"] for row in result["rows"]}
    assert {"rigid mjx", "pointmass", "annealer iteration (pointmass)", "evosax SimulatedAnnealing (pointmass)"} <= names
    assert any(name.startswith("mujoco.rollout") for name in names)
    assert any(name.startswith("rigid mujoco backend") for name in names)
    for row in result["rows"]:
        assert "error" not in row, row
        assert row["seconds"] > 0
    printed = capsys.readouterr().out
    assert "device:" in printed and "timing the point-mass spider" in printed  # progress per group of rows
    assert f"wrote {out} and {out.with_suffix('.png')}" in printed
    assert out.with_suffix(".png").stat().st_size > 0  # the throughput plot


def test_kernel_profile_sums_device_kernels_only(tmp_path, monkeypatch):
    import gzip
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "experiments"))
    import profile_kernels

    events = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/host:CPU"}},
              {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/device:GPU:0"}},
              {"ph": "X", "pid": 1, "name": "cuGraphLaunch", "dur": 500.0},
              {"ph": "X", "pid": 2, "name": "loop_add_fusion", "dur": 30.0},
              {"ph": "X", "pid": 2, "name": "loop_add_fusion", "dur": 50.0},
              {"ph": "X", "pid": 2, "name": "input_reduce_fusion", "dur": 20.0}]
    trace = tmp_path / "perfetto_trace.json.gz"
    with gzip.open(trace, "wt") as f:
        json.dump({"traceEvents": events}, f)
    kernels = profile_kernels.kernel_times(trace)
    assert kernels == {"loop_add_fusion": (2, 80.0), "input_reduce_fusion": (1, 20.0)}
    result = profile_kernels.summary(kernels, {"substeps_per_evaluation": 2}, top=1)
    assert result["device_time_ms"] == 0.1 and result["kernel_launches"] == 3
    assert result["kernels"] == [{"kernel": "loop_add_fusion", "launches": 2, "total_ms": 0.08, "mean_us": 40.0,
                                  "share": 0.8, "launches_per_substep": 1.0}]


def test_bench_runs_only_the_groups_asked_for(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--smoke", "--groups", "pointmass", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["groups"] == ["pointmass"]
    assert {row["row"] for row in result["rows"]} == {"pointmass"}
    capsys.readouterr()
    assert cli.main(["bench", "--smoke", "--groups", "gpu"]) == 2  # a choice it does not know: one sentence
    err = capsys.readouterr().err
    assert "invalid choice 'gpu' for argument '--groups'" in err and err.count("\n") == 1
    assert cli.main(["bench", "--smoke", "--groups", "pointmass", "--foot-tips", "sphere", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--foot-tips applies to the rigid and warp groups only" in err and err.count("\n") == 1


def test_the_function_benchmark_prints_every_method_with_float64_results(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--smoke", "--groups", "functions", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rows = result["functions"]
    methods = ["sa (ours)", "sa (per-chain)", "sa (paper)", "dual_annealing", "evosax SA", "CMA-ES", "sep-CMA-ES",
               "LM-MA-ES", "CR-FM-NES", "BIPOP-CMA-ES"]
    assert [(r["function"], r["method"]) for r in rows] == [(f, m) for f in ("ackley", "rotated-ellipsoid")
                                                            for m in methods]
    assert [r["runs"] for r in rows] == [32, 32, 32, 2, 32, 2, 2, 2, 2, 4] * 2
    for r in rows[:10]:  # Ackley is >= 0 everywhere and < its value at a random point after 200 evaluations
        assert 0 <= r["best"] <= r["median"] <= r["worst"] < 22.0
    for r in rows[10:]:  # the ellipsoid's value at its box's corner opposite the optimum bounds it
        assert 0 <= r["best"] <= r["median"] <= r["worst"] < 1e4 * 2 * 6.5**2
    printed = capsys.readouterr().out
    assert "median best" in printed and "dual_annealing" in printed


def test_the_function_benchmark_runs_the_methods_asked_for_and_names_an_unknown_one(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "--smoke", "--groups", "functions", "--function-methods", "CMA-ES", "sa (ours)",
                     "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["functions"]
    assert [r["method"] for r in rows] == ["sa (ours)", "CMA-ES"] * 2  # in the table's order
    capsys.readouterr()
    assert cli.main(["bench", "--smoke", "--groups", "functions", "--function-methods", "SA", "--out", str(out)]) == 2
    assert "--function-methods names an unknown method 'SA'; the methods are 'sa (ours)'" in capsys.readouterr().err
    assert cli.main(["bench", "--smoke", "--groups", "pointmass", "--function-methods", "CMA-ES"]) == 2
    assert "--function-methods applies to the functions group only" in capsys.readouterr().err
