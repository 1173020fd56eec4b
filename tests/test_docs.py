"""The documentation cannot drift from the code: the configuration reference is the settings'
own, every page the README points to exists, and the linter passes."""
import inspect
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
    public (in ``fem_avalanche.__all__``, or ``fa.PACKAGE.NAME`` in a subpackage's ``__all__``): the
    docs show the API that exists."""
    import fem_avalanche as fa

    pages = ["README.md", "docs/user-guide.md", "docs/architecture.md", "docs/solitons.md"]
    blocks = 0
    for page in pages:
        with open(os.path.join(ROOT, page)) as f:
            text = f.read()
        for code in re.findall(r"```python\n(.*?)```", text, re.S):
            compile(code, page, "exec")
            blocks += 1
            missing = {n for n in re.findall(r"\bfa\.(\w+)\b(?!\.)", code)} - set(fa.__all__)
            for pkg, name in re.findall(r"\bfa\.(\w+)\.(\w+)", code):
                sub = getattr(fa, pkg, None)
                if not (inspect.ismodule(sub) and (name in getattr(sub, "__all__", ()) or
                                                   inspect.ismodule(getattr(sub, name, None)))):
                    missing.add(f"{pkg}.{name}")
            assert not missing, (page, missing)
            for line in re.findall(r"^(?:from fem_avalanche\S* import .*|import fem_avalanche.*)$", code, re.M):
                exec(line, {})  # the modules and names a block imports exist
    assert blocks >= 5


# names in backquotes that are a script's variables or another package's, not this code's
OTHERS = {"fa", "np", "sp", "scipy", "numpy", "skfem", "pyamg", "gmsh", "meshio", "PETSc", "dolfinx", "ngsolve",
          "mpi4py", "dask", "pyvista", "petsc4py", "numba", "self", "cfg", "os", "matplotlib", "sys", "state", "args",
          "ck", "S", "u", "rep", "st", "sol", "summary", "record", "sim", "system", "loop", "disc", "threadpoolctl",
          "pathlib", "typeguard"}
RUN_FILES = r"\.(npz|csv|vtu|pvtu|pvd|png|gif|pdf|json|txt|log|lock|svg)$"


def _package_modules() -> dict:
    import pkgutil

    import fem_avalanche

    return {"fem_avalanche": None, **{m.name: m for m in pkgutil.walk_packages(fem_avalanche.__path__, "fem_avalanche.")
                                      if not m.name.endswith("__main__")}}


def _follow(obj, attrs) -> bool:
    for a in attrs:
        if obj is None:
            return True  # a dataclass field's value: its attributes are its type's
        if hasattr(obj, a):
            obj = getattr(obj, a)
        elif a in getattr(obj, "__dataclass_fields__", {}) or (
                isinstance(obj, type) and re.search(rf"\bself\.{a}\b[^=\n]*=", inspect.getsource(obj))):
            obj = None  # a field, or an attribute its instances are given
        else:
            return False
    return True


def _exists(dotted: str, modules: dict) -> bool:
    """A module of the package (by its dotted tail), an attribute chain from one, or from a class
    of one (``Adapter.dx_fine``, ``checkpoint.LAYOUT``, ``onedim.arclength``)."""
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        head = ".".join(parts[:i])
        for name in modules:
            if name in (head, f"fem_avalanche.{head}") or name.endswith(f".{head}"):
                if _follow(importlib.import_module(name), parts[i:]):
                    return True
    for name in modules:
        obj = getattr(importlib.import_module(name), parts[0], None)
        if isinstance(obj, type) and _follow(obj, parts[1:]):
            return True
    return False


def test_every_module_path_name_and_config_key_the_docs_quote_exists():
    """What the README and the docs pages quote in backquotes outside code blocks: a path (``.py``,
    ``.toml``, ``.msh``, ``.md``) exists in the repository, a ``section.key`` is a config key, and a
    dotted name (``checkpoint.LAYOUT``, ``Adapter.dx_fine``) is a module, function, class or
    attribute of the package. The dated notes keep the names of their day and are not read."""
    files = set()
    for d, _, names in os.walk(ROOT):
        if "/." not in d and "__pycache__" not in d:
            files |= {os.path.relpath(os.path.join(d, n), ROOT) for n in names}
    basenames = {os.path.basename(f) for f in files}
    modules = _package_modules()
    pages = ["README.md"] + [f"docs/{p}" for p in sorted(os.listdir(os.path.join(ROOT, "docs"))) if p.endswith(".md")]
    bad, quoted = [], 0
    for page in pages:
        with open(os.path.join(ROOT, page)) as f:
            text = re.sub(r"```.*?```", "", f.read(), flags=re.S)
        for tok in re.findall(r"`([^`\n]+)`", text):
            t = tok.strip().split("(")[0]
            if not t or " " in tok or "=" in t or t.startswith("-") or re.search(r"\b(DIR|NAME|FILE|RUN|OUT)\b", t):
                continue
            quoted += 1
            if re.fullmatch(r"[\w./-]+\.(py|toml|msh|md)", t):
                found = (t in files or f"fem_avalanche/{t}" in files or f"docs/{t}" in files) if "/" in t else (
                    t in basenames)
                if not found:
                    bad.append((page, tok))
            elif re.search(RUN_FILES, t):
                continue
            elif (m := re.fullmatch(r"([a-z_]+)\.(\w+)", t)) and m.group(1) in config.SCHEMA:
                if m.group(2) not in config.SCHEMA[m.group(1)]:
                    bad.append((page, tok))
            elif re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)+", t) and t.split(".")[0] not in OTHERS:
                if not _exists(t, modules):
                    bad.append((page, tok))
    assert quoted > 500
    assert not bad, bad
