"""The package type-checks: mypy at the strictness pyproject.toml documents ([tool.mypy]: the
default, annotated functions' bodies checked) finds no error."""
import shutil
import subprocess

import pytest

from conftest import ROOT


@pytest.mark.skipif(shutil.which("mypy") is None, reason="mypy is not installed (pip install -e '.[test]')")
def test_mypy_finds_no_error(tmp_path):
    proc = subprocess.run(["mypy", "--cache-dir", str(tmp_path / "cache")], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert "Success: no issues found" in proc.stdout
