"""data/README.md is the index that data/ and the documents give (experiments/data_index.py)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_data_index_is_what_data_and_the_documents_give():
    check = subprocess.run([sys.executable, str(ROOT / "experiments" / "data_index.py"), "--check"],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr


def test_the_index_finds_an_entry_s_first_mention_and_its_command(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments"))
    import data_index

    doc = tmp_path / "doc.md"
    doc.write_text("# Section A\n```bash\nspider-mjx anneal --out data/x_cpu\n```\nThe table reads data/x_cpu.\n"
                   "# Section B\n`python experiments/y.py`\nand data/y_cpu.json here; data/y_cpu.json2 is another.\n")
    texts = {doc: doc.read_text().splitlines()}
    assert data_index.first_mention("data/x_cpu", texts)[1:] == ("Section A", "spider-mjx anneal --out data/x_cpu")
    where, section, command = data_index.first_mention("data/y_cpu.json", texts)
    assert section == "Section B" and command == "python experiments/y.py (nearest above)"
    assert data_index.first_mention("data/z_cpu", texts) is None
