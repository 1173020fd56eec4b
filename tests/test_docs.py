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
    pages += [os.path.join(ROOT, "docs", "notes", p) for p in os.listdir(os.path.join(ROOT, "docs", "notes"))
              if p.endswith(".md")]
    for path in [os.path.join(ROOT, "README.md")] + pages:
        with open(path) as f:
            for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", f.read()):
                if "://" not in target:
                    assert os.path.exists(os.path.join(os.path.dirname(path), target)), (path, target)


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff is not installed (pip install -e '.[test]')")
def test_ruff_passes():
    proc = subprocess.run(["ruff", "check", "--quiet", ROOT], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]


def test_python_in_the_docs_compiles_and_names_the_public_api():
    """Every Python block of the README and the guides compiles, and every ``fa.NAME`` it uses is
    public (in ``fem_avalanche.__all__``): the docs show the API that exists."""
    import fem_avalanche as fa

    pages = ["README.md", "docs/user-guide.md", "docs/architecture.md", "docs/solitons.md"]
    blocks = 0
    for page in pages:
        with open(os.path.join(ROOT, page)) as f:
            text = f.read()
        for code in re.findall(r"```python\n(.*?)```", text, re.S):
            compile(code, page, "exec")
            blocks += 1
            missing = {n for n in re.findall(r"\bfa\.(\w+)", code)} - set(fa.__all__)
            assert not missing, (page, missing)
            for line in re.findall(r"^(?:from fem_avalanche\S* import .*|import fem_avalanche.*)$", code, re.M):
                exec(line, {})  # the modules and names a block imports exist
    assert blocks >= 5
