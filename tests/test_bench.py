"""The benchmark command runs every row (tiny sizes; nothing about speed is asserted)."""

import json

from spider_mjx import cli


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
    assert "device:" in capsys.readouterr().out
    assert out.with_suffix(".png").stat().st_size > 0  # the throughput plot
