"""The documentation cannot drift from the code: the configuration reference is the settings'
own, every page the README points to exists, and the linter passes."""
import os
import re
import shutil
import subprocess
import sys

import pytest

from fem_avalanche.config import loader as config

from conftest import ROOT

sys.path.insert(0, os.path.join(ROOT, "docs"))
import reference  # noqa: E402  (docs/reference.py)


def test_configuration_reference_is_generated_from_the_settings():
    with open(reference.GUIDE) as f:
        text = f.read()
    assert reference.splice(text, config.reference_table()) == text, "stale: run python docs/reference.py"
    for section, keys in config.SCHEMA.items():
        for key in keys:
            assert f"`{section}.{key}`" in text


def test_readme_is_short_and_its_links_resolve():
    with open(os.path.join(ROOT, "README.md")) as f:
        readme = f.read()
    assert len(readme.encode()) <= 8192
    pages = [os.path.join(ROOT, "docs", p) for p in os.listdir(os.path.join(ROOT, "docs")) if p.endswith(".md")]
    for path in [os.path.join(ROOT, "README.md")] + pages:
        with open(path) as f:
            for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", f.read()):
                if "://" not in target:
                    assert os.path.exists(os.path.join(os.path.dirname(path), target)), (path, target)


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff is not installed (pip install -e '.[test]')")
def test_ruff_passes():
    proc = subprocess.run(["ruff", "check", "--quiet", ROOT], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]
