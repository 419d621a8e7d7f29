"""The docs' tables are what their data give (experiments/tables.py): a table edited by hand, or data changed
without the docs, fails here."""

import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))
import tables  # noqa: E402


@pytest.mark.parametrize("document", tables.DOCUMENTS, ids=lambda p: p.name)
def test_every_block_of_a_document_is_what_its_data_give(document):
    assert tables.rewritten(document) == document.read_text(), (
        f"{document.name} is stale: run `python experiments/tables.py docs`")


def test_every_finished_entry_of_the_data_is_shown_somewhere():
    shown = {(m.group(2), m.group(3)) for d in tables.DOCUMENTS for m in tables.BLOCK.finditer(d.read_text())}
    for state_path in sorted(tables.DATA.glob("*/reproduce.json")):
        state = json.loads(state_path.read_text())
        done = {name for name, record in state["entries"].items() if record["status"] == "done"}
        assert done <= {name for scale, name in shown if scale == state["scale"]}, done


def test_a_block_is_rebuilt_from_the_entrys_files_and_says_where_they_came_from(tmp_path):
    data = tmp_path / "data"
    run = data / "cpu" / "main-job" / "run"
    run.mkdir(parents=True)
    summary = {"model": "pointmass", "optimizer": "sa", "chains": 4, "iterations": 10, "evaluations": 44,
               "best_energy": -1.5, "speed_body_lengths_per_s": 2.0, "wall_time_s": 3.0}
    (run / "summary.json").write_text(json.dumps(summary))
    state = {"scale": "cpu", "entries": {"main-job": {"status": "done", "steps": {"run": {
        "status": "done", "wall_s": 90.0, "device": "Some CPU, 2 cores", "commit": "abcdef0123",
        "finished": "2026-12-25T12:00:00+00:00"}}}}}
    (data / "cpu" / "reproduce.json").write_text(json.dumps(state))
    document = tmp_path / "doc.md"
    document.write_text("Before.\n<!-- reproduce cpu main-job -->\nhand-typed\n<!-- /reproduce -->\nAfter.\n")
    text = tables.rewritten(document, data)
    assert text.startswith("Before.\n<!-- reproduce cpu main-job -->\n##### run\n\n| model |")
    assert "| pointmass | sa | 4 | 10 | 44 | -1.50 | 2.00 | 3 |" in text
    assert "commit abcdef0, Some CPU, 2 cores, 2026-12-25, 1.5 min.\n<!-- /reproduce -->\nAfter.\n" in text
    shutil.rmtree(data / "cpu" / "main-job")
    (data / "cpu" / "reproduce.json").write_text(json.dumps({"scale": "cpu", "entries": {}}))
    assert "Not measured at the cpu scale with the current code" in tables.rewritten(document, data)


def test_a_data_block_is_its_files_table_with_a_link_and_names_only_files_of_data(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "bits.md").write_text("# Its own title\n\n| run | wall (s) |\n|---|---|\n| 0 | 1.5 |\n")
    probe = {"device": "Some GPU", "bytes_limit": 2e9, "rows": [{
        "model": "pointmass", "scored_s": 3.0, "evaluation_bytes_per_candidate": 12_800.0,
        "max_chains_one_evaluation_estimate": 150_000, "checks": [
            {"batch": 8192, "ran": True, "fits": True, "run_s": 0.5},
            {"batch": 1 << 20, "ran": True, "fits": False, "error": "RESOURCE_EXHAUSTED"},
            {"batch": 1 << 21, "compiled": True, "ran": False}],
        "annealer": [{"micro_batch": None, "chunk_bytes_per_chain": 64_000.0, "max_chains_estimate": 31_000}]}]}
    (tmp_path / "data" / "probe.json").write_text(json.dumps(probe))
    (tmp_path / "docs").mkdir()
    document = tmp_path / "docs" / "doc.md"
    document.write_text("<!-- data data/bits.md -->\nold\n<!-- /data -->\n<!-- data data/probe.json -->\n<!-- /data -->\n")
    text = tables.rewritten(document, tmp_path / "data", tmp_path)
    assert text.startswith("<!-- data data/bits.md -->\n| run | wall (s) |\n|---|---|\n| 0 | 1.5 |\n\n"
                           "From [`data/bits.md`](../data/bits.md).\n<!-- /data -->\n")
    assert ("| pointmass | 3 | 12.8 kB | 150 k | 8,192 ran (0.5 s); 1.05 M out of memory; 2.1 M compiled, not run "
            "| 64 kB | 31,000 |") in text
    assert "(XLA's limit on the device: 2 GB.)" in text
    document.write_text("<!-- data data/none.md -->\n<!-- /data -->\n")
    with pytest.raises(ValueError, match="a data block names 'data/none.md', which is no file of data/"):
        tables.rewritten(document, tmp_path / "data", tmp_path)
