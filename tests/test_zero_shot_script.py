"""benchmarks/zero_shot.py: its output CSV keeps the rows of earlier calls."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
spec = importlib.util.spec_from_file_location("zero_shot_script", ROOT / "benchmarks" / "zero_shot.py")
zero_shot = importlib.util.module_from_spec(spec)
spec.loader.exec_module(zero_shot)


def test_a_second_call_appends_to_the_rows_of_the_first(tmp_path):
    out = tmp_path / "sub" / "zs.csv"
    zero_shot.start_csv(out)  # new: the header
    with open(out, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=zero_shot.COLUMNS).writerow({c: 1 for c in zero_shot.COLUMNS})
    zero_shot.start_csv(out)  # a second seed into the same file
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 1 and list(rows[0]) == list(zero_shot.COLUMNS)
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(SystemExit, match="holds another table"):
        zero_shot.start_csv(other)
    assert other.read_text() == "a,b\n1,2\n"  # left as it was
