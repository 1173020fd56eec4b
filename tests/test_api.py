"""The scripted route: the public API is complete, safe to misuse, and keeps the final state."""
import os
import re

import numpy as np
import pytest

import fem_avalanche as fa
from fem_avalanche.runner import checkpoint

from conftest import MESHES, small_config

SUBPACKAGES = ("config", "meshing", "solver", "onedim", "runner", "viz", "study")


def test_public_names_exist():
    missing = [n for n in fa.__all__ if not hasattr(fa, n)]
    assert not missing


def test_the_api_is_curated_and_each_subpackage_says_what_it_holds():
    """The top level exports the calls, results, config and errors a user needs (no modules,
    nothing twice); each subpackage's ``__init__`` has a docstring naming each of its modules and an
    ``__all__`` whose names exist; no two modules of the package share a name."""
    import importlib
    import inspect
    import pkgutil

    assert len(fa.__all__) == len(set(fa.__all__)) and len(fa.__all__) <= 60
    assert not [n for n in fa.__all__ if inspect.ismodule(getattr(fa, n))]
    names = {}
    for pkg in SUBPACKAGES:
        sub = importlib.import_module(f"fem_avalanche.{pkg}")
        assert sub.__all__ and not [n for n in sub.__all__ if not hasattr(sub, n)], pkg
        modules = [m.name for m in pkgutil.iter_modules(sub.__path__)]
        assert not [m for m in modules if f"``{m}``" not in sub.__doc__], (pkg, sub.__doc__)
        assert not [n for n in sub.__all__ if n in modules], pkg  # no name hides a module
        for m in modules:
            names.setdefault(m, []).append(pkg)
    assert not {m: p for m, p in names.items() if len(p) > 1 and m != "__main__"}


def test_every_public_class_and_function_has_its_numpydoc_sections():
    """What fem_avalanche and its subpackages export: a function documents its ``Parameters``
    (if it takes any) and its ``Returns`` (unless it returns None); a class its ``Parameters`` or
    ``Attributes``; an exception class its docstring. Each section lists every argument by name."""
    import importlib
    import inspect

    undocumented = []
    for pkg in ("", *SUBPACKAGES):
        mod = importlib.import_module("fem_avalanche" + (f".{pkg}" if pkg else ""))
        for name in mod.__all__:
            obj = getattr(mod, name)
            doc = inspect.getdoc(obj) or ""
            if isinstance(obj, type) and issubclass(obj, BaseException):
                ok = bool(doc)
            elif isinstance(obj, type):
                ok = "Parameters\n----------" in doc or "Attributes\n----------" in doc
            elif inspect.isfunction(obj):
                sig = inspect.signature(obj)
                args = [p for p in sig.parameters if p not in ("self", "cls")]
                section = doc.split("Parameters\n----------", 1)[1] if "Parameters\n----------" in doc else ""
                listed = set(re.findall(r"^\**(\w+)", section, re.M)) | {
                    a for line in re.findall(r"^([\w, *]+)(?: :|$)", section, re.M) for a in re.findall(r"\w+", line)}
                ok = (not args or not set(args) - listed) and (
                    sig.return_annotation in (None, "None") or "Returns\n-------" in doc)
            else:
                continue
            if not ok:
                undocumented.append(f"{mod.__name__}.{name}")
    assert not undocumented, undocumented


def test_stepper_on_an_inflow_domain_needs_the_inflow_values():
    dom = fa.meshing.load_mesh(os.path.join(MESHES, "chute_small.msh"))
    system = fa.solver.P1System(dom, fa.Parameters())
    assert len(system.dirichlet) > 0
    with pytest.raises(ValueError, match="u_dirichlet"):
        fa.solver.BDF2(system)
    stepper = fa.solver.BDF2(system, u_dirichlet=(2.0, 0.0))
    u = stepper.initial_state(np.concatenate([np.full(system.n, 3.0), np.ones(system.n)])).u
    assert np.all(u[system.dirichlet] == 2.0) and np.all(u[system.n + system.dirichlet] == 0.0)


def test_advance_defaults_to_time_t_end():
    dom = fa.meshing.rectangle(20.0, 1.0, 1.0)
    stepper = fa.solver.BDF2(fa.solver.P1System(dom, fa.Parameters()), fa.TimeOptions(t_end=0.3),
                             fa.SolverOptions(linear="direct"))
    state = stepper.advance(stepper.initial_state(fa.Initial(x_center=5.0, width=5.0)(dom)))
    assert state.t == pytest.approx(0.3, rel=1e-12)


def test_settings_check_their_ranges_from_python_too():
    with pytest.raises(fa.ConfigError, match="time.dt_init"):
        fa.TimeOptions(dt_init=10.0)
    with pytest.raises(fa.ConfigError, match="solver.linear"):
        fa.SolverOptions(linear="cholesky")
    with pytest.raises(fa.ConfigError, match="parameters.phi"):
        fa.Parameters(phi=0.0)
    with pytest.raises(fa.ConfigError, match="mesh.gamma"):
        fa.Config().updated(mesh=dict(gamma=1.0))


def test_config_round_trips_through_toml(tmp_path):
    cfg = small_config(mesh=dict(Lx=40.0, dy=0.25), fields=dict(phi='0.5 + 0.0 * x'), time=dict(adaptive=False))
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    assert fa.load_config(str(path)) == cfg


def test_the_initial_fields_are_set_before_the_run_and_checked(tmp_path):
    """sim.h and sim.A take the initial fields (checked: one finite value per dof, h > 0, A >= 0)
    before the run, which starts from them; after it they are refused."""
    cfg = small_config(mesh=dict(Lx=30.0, Ly=2.0, dx=1.0), initial=dict(x_center=8.0), time=dict(t_end=0.5),
                       output=dict(interval=0.5))
    sim = fa.Simulation(cfg)
    h = sim.h + 0.1 * np.sin(sim.domain.dof_coords[0] / 3.0)
    sim.h = h
    for bad in (h[:-1], -h, np.full_like(h, np.nan), "abc"):
        with pytest.raises(fa.ArgumentError, match="h must be"):
            sim.h = bad
    with pytest.raises(fa.ArgumentError, match="A must be"):
        sim.A = -sim.A - 1.0
    sim.run(str(tmp_path / "r"))
    frame = fa.load_run(str(tmp_path / "r")).frames[0][1]  # t = 0: the fields given
    import meshio
    np.testing.assert_array_equal(meshio.read(frame).point_data["h"], h[sim.domain.dof])
    with pytest.raises(fa.ArgumentError, match="before the run"):
        sim.h = h


def test_run_keeps_the_final_state(tmp_path):
    cfg = small_config(mesh=dict(Lx=30.0, Ly=2.0, dx=1.0), initial=dict(x_center=8.0), time=dict(t_end=1.0),
                       output=dict(interval=1.0))
    sim = fa.Simulation(cfg)
    ini = fa.Initial(x_center=8.0)(sim.domain)  # before the run h and A are the initial fields
    np.testing.assert_array_equal(np.concatenate([sim.h, sim.A]), ini)
    summary = sim.run(str(tmp_path))
    ck = checkpoint.read(str(tmp_path))
    np.testing.assert_array_equal(sim.state.u, ck["states"][-1])
    np.testing.assert_array_equal(np.concatenate([sim.h, sim.A]), sim.state.u)
    assert summary.t == sim.state.t == 1.0


def test_lattice_noise_is_the_same_field_on_every_mesh():
    """initial.noise_length > 0: the noise is drawn on a lattice and interpolated, so meshes of
    any size carry the same field where their nodes coincide, periodic or walled; per-dof noise
    is another field on every mesh."""
    from fem_avalanche.meshing.domain import rectangle

    def field(ini, dom):
        u = ini(dom)
        return dict(zip(map(tuple, np.round(dom.dof_coords.T, 9)), u[: dom.ndof]))

    ini = fa.Initial(noise=0.1, noise_length=8.0, seed=5, x_center=40.0)
    for walls in ({}, dict(bottom="wall", top="wall")):
        coarse, fine = field(ini, rectangle(96.0, 48.0, 2.0, **walls)), field(ini, rectangle(96.0, 48.0, 0.5, **walls))
        assert set(coarse) <= set(fine)
        assert max(abs(coarse[k] - fine[k]) for k in coarse) < 1e-12
        # the noise is on: h on the deposit varies by up to the amplitude, not more
        h = np.array([v for k, v in fine.items() if abs(k[0] - 40.0) > 30])
        assert 0.02 < h.std() / 2.285 < 0.1 and np.abs(h / 2.285 - 1).max() <= 0.1 + 1e-12
    per_dof = fa.Initial(noise=0.1, seed=5, x_center=40.0)
    a, b = field(per_dof, rectangle(96.0, 48.0, 2.0)), field(per_dof, rectangle(96.0, 48.0, 0.5))
    assert max(abs(a[k] - b[k]) for k in a) > 0.05


def test_show_progress_prints_a_run_s_steps_from_python(tmp_path):
    import io
    import logging

    stream = io.StringIO()
    handler = fa.show_progress(stream)
    try:
        cfg = small_config(mesh=dict(Lx=30.0, Ly=2.0, dx=1.0), initial=dict(x_center=8.0), time=dict(t_end=0.5))
        summary = fa.Simulation(cfg).run(str(tmp_path))
    finally:
        logging.getLogger("fem_avalanche").removeHandler(handler)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("mesh: ")
    assert lines[1] == "scheme: " + cfg.scheme.describe()  # what is solved, before the steps
    assert sum(line.startswith("t = ") for line in lines) == summary.steps  # one event per step


def test_a_missing_optional_package_names_its_extra(monkeypatch, tmp_path, capsys):
    import sys

    from fem_avalanche.cli import main
    from fem_avalanche.extras import MissingExtra, require

    monkeypatch.setitem(sys.modules, "gmsh", None)  # import gmsh now raises ImportError
    with pytest.raises(MissingExtra, match=r'pip install "fem_avalanche\[mesh\]"'):
        require("gmsh")
    assert main(["mesh", "straight", "--out", str(tmp_path / "c.msh")]) == 2
    assert "fem_avalanche[mesh]" in capsys.readouterr().err
