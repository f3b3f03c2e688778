"""The lever scripts under docs/levers/ refuse a bad input by name before running anything."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_error_anatomy_refuses_too_few_plants(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "docs" / "levers" / "error_anatomy.py"), "--plants", "1"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert "--plants must be a whole number from 2 to 1000 (a split across plants needs two); got 1" in out.stderr
    assert not list(tmp_path.iterdir())
