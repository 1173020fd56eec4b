"""Every example runs, in its short mode, as a user would start it (so no example rots)."""
import importlib.util
import json
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

import fem_avalanche as fa
from fem_avalanche.config import loader as config
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import Simulation

from conftest import EXAMPLES


def run_example(script, *args, cwd):
    proc = subprocess.run([sys.executable, os.path.join(EXAMPLES, script), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    return proc.stdout


def example(script):
    """An example's module, imported from its file (its ``main(argv)`` returns its numbers)."""
    spec = importlib.util.spec_from_file_location(script.removesuffix(".py"), os.path.join(EXAMPLES, script))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_script_runs_from_python_and_keeps_the_final_state(tmp_path):
    out = str(tmp_path / "run")
    got = example("script.py").main(["--short", "--out", out])
    assert got["t"] == 5.0
    d = read_diagnostics(os.path.join(out, "diagnostics.csv"))
    # the state the script read from memory is the one the run saved
    assert got["mass"] == d["mass"][-1] and got["mass_drift"] == d["mass_drift"][-1]


def test_script_refuses_to_mix_two_runs_in_one_directory(tmp_path):
    """Run, then run again into the same directory: refused (exit 2, one line) unless --force,
    which replaces the first run's frames, so fields.pvd lists every VTU file there."""
    out = str(tmp_path / "run")
    run_example("script.py", "--short", "--out", out, cwd=tmp_path)
    proc = subprocess.run([sys.executable, os.path.join(EXAMPLES, "script.py"), "--short", "--out", out],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and "not empty" in proc.stderr and "Traceback" not in proc.stderr
    example("script.py").main(["--out", out, "--force", "--short"])
    vtu = sorted(f for f in os.listdir(out) if f.endswith(".vtu"))
    listed = sorted(os.path.basename(path) for _, path in fa.load_run(out).frames)
    assert vtu == listed


def test_fig1_short():
    (row,) = example("fig1.py").main(["--short"])
    assert (row["phi"], row["delta0"], row["alpha"], row["m"]) == (0.5, 1.15, 0.025, 62.0)
    assert abs(row["V"] / 0.86 - 1) < 0.05  # V within 5% of the paper's 0.86 (docs/solitons.md: -2.5%)


def test_growth_rate_short(tmp_path):
    (row,) = example("growth_rate.py").main(["--short", "--out", str(tmp_path / "g.csv")])
    assert (tmp_path / "g.csv").exists()
    assert row["lambda_1d"] < 0 and row["rate_2d"] < 0  # q = 0.15 lies outside the unstable band


@pytest.mark.parametrize("name", ["obstacle", "runout", "converging"])
def test_chute_examples_short(name, tmp_path):
    out = str(tmp_path / name)
    run_example("chutes.py", name, "--short", "--out", out, cwd=tmp_path)
    assert os.path.exists(os.path.join(out, "front.png")) and os.path.exists(os.path.join(out, "h_t2.png"))
    if name == "obstacle":  # the hole is drawn in the colour of what is not domain, not white (thick)
        import matplotlib.colors
        import matplotlib.image

        from fem_avalanche.viz.paper import NOT_DOMAIN

        img = matplotlib.image.imread(os.path.join(out, "h_t2.png"))[..., :3]
        hole = np.abs(img - np.array(matplotlib.colors.to_rgb(NOT_DOMAIN))).max(-1) < 0.02
        assert hole.mean() > 0.005  # the cylinder: about 1% of the picture
    if name == "runout":
        assert os.path.exists(os.path.join(out, "deposit.csv"))


def test_own_chute_example_meshes_runs_and_draws_a_chute_of_its_own(tmp_path):
    """examples/own_chute.py (short): gmsh's API makes the funnel with its obstacle as a hole, the
    boundary carries the three names the solver reads, and the run through it ends with its mass
    balanced and its pictures drawn."""
    out = tmp_path / "own"
    shown = run_example("own_chute.py", "--short", "--out", str(out), cwd=tmp_path)
    assert "wall:" in shown and "inflow:" in shown and "outflow:" in shown
    dom = fa.meshing.load_mesh(str(out / "own_chute.msh"))
    assert set(dom.boundaries) == {"wall", "inflow", "outflow"}
    x = dom.mesh.p[0, dom.mesh.facets[:, dom.boundaries["inflow"]]]
    assert np.all(x == 0.0)  # the inflow is the line at x = 0: downhill is +x
    d = read_diagnostics(str(out / "run" / "diagnostics.csv"))
    assert d["t"][-1] == 2.0 and np.abs(d["mass_balance"]).max() < 1e-10
    assert (out / "run" / "h_t2.png").stat().st_size > 10_000


# The TOML examples too small to need a script: each shortened (and shrunk where its mesh is
# large), run through the library, with mass exact.
SHRINK = {"fig3.toml": {"mesh.Lx": 60.0, "mesh.Ly": 12.0, "mesh.dx": 1.0},
          "fig3_adaptive.toml": {"mesh.Lx": 60.0, "mesh.Ly": 12.0, "adapt.dx_min": 1.0, "adapt.dx_max": 2.0,
                                 "adapt.body_dx": 2.0, "initial.x_center": 20.0},
          "beta_sign.toml": {"mesh.Ly": 6.0},
          "lab_chute.toml": {"mesh.Lx": 200.0, "mesh.Ly": 40.0, "adapt.dx_min": 1.0, "adapt.dx_max": 4.0}}


TOMLS = sorted(f for f in os.listdir(EXAMPLES) if f.endswith(".toml"))
SWEEPS = [f for f in TOMLS if "[sweep]" in open(os.path.join(EXAMPLES, f)).read()]
RUNS = [f for f in TOMLS if f not in SWEEPS]


@pytest.mark.parametrize("name", SWEEPS)
def test_sweep_examples_expand_and_validate(name):
    """Their short mode: every member expanded and checked as its own command would be (the
    sweep machinery itself runs in tests/test_sweep.py)."""
    from fem_avalanche.study import sweep
    spec = sweep.load(os.path.join(EXAMPLES, name))
    assert len(spec["members"]) >= 4
    for member in spec["members"]:
        sweep.validate(member)


@pytest.mark.parametrize("name", RUNS)
def test_toml_examples_load_and_run_shortened(name, tmp_path):
    cfg = config.load(os.path.join(EXAMPLES, name))
    if cfg.mesh.kind != "file" and cfg.mesh.Lx * cfg.mesh.Ly / cfg.mesh.dx ** 2 > 20000:
        assert name in SHRINK, f"{name}: large mesh; give it a shrunk version in SHRINK"
    short = dict(SHRINK.get(name, {}), **{"time.t_end": 0.5, "output.interval": 0.5})
    cfg = config.load(os.path.join(EXAMPLES, name), short)
    summary = Simulation(cfg).run(str(tmp_path / "run"))
    assert summary.t == 0.5 and summary.steps > 0
    d = read_diagnostics(str(tmp_path / "run" / "diagnostics.csv"))
    assert np.abs(d["mass_balance"]).max() < 1e-8  # closed to Newton's residual on open chutes


BENCHMARKS = os.path.join(os.path.dirname(EXAMPLES), "benchmarks")


BENCHMARK_RUNS = {  # script, arguments (DIR: the test's directory), rows printed after the header
    "step": ("step.py", ["--nodes", "3000", "--plain-max", "3000"], 2),
    "fig3": ("fig3.py", ["--dx", "15", "--t-end", "0.5", "--out", "DIR/fig3"], 1),
    "fig3-adaptive": ("fig3.py", ["--adapt", "2", "--t-end", "0.1", "--out", "DIR/ad"], 1),
    "solitons": ("solitons.py", ["--short", "--out", "DIR/sol"], 1),
    "planar_front": ("planar_front.py", ["--dx-min", "2,1,0.5", "--t-end", "0.5", "--out", "DIR/pl"], 3),
    "timings": ("timings.py", ["--short", "--case", "quickstart", "--case", "soliton-h0", "--out", "DIR/tm"],
                5),  # the machine, a blank line, the markdown header and rule, then a row per case
    "schemes": ("schemes.py", ["--dx-min", "2,1", "--t-end", "0.5", "--only", "lumped,gauss_all_consistent",
                               "--out", "DIR/sc"], 5),  # the markdown rule line, then two rows per variant
    "time_to_answer": ("time_to_answer.py", ["run", "--out", "DIR/tta", "--t-end", "1", "--set", "mesh.Lx=60",
                                             "--set", "mesh.Ly=30", "--set", "initial.x_center=15", "--window",
                                             "0.5:1"], 5),  # limits, the parts' header, rule and row, planar
    "peers": ("peers.py", ["--nodes", "2000", "--repeat", "1", "--only", "project"], 1),  # dolfinx: not here
    "schemes-pattern": ("schemes.py", ["--pattern"], 3),  # the rule line, then P1's and P2's rows
    "schemes-cost": ("schemes.py", ["--cost", "2000", "--repeat", "1", "--only", "lumped,gauss_all_consistent",
                                    "--gauss-degrees", "4,2"], 5),  # the header and rule, then a row a rule
    "schemes-degree-4": ("schemes.py", ["--dx-min", "2", "--t-end", "0.5", "--only", "gauss_all_consistent",
                                        "--gauss-degree", "4", "--out", "DIR/s4"], 2),  # the rule line, one row
}


@pytest.mark.parametrize("name", sorted(BENCHMARK_RUNS))
def test_benchmarks_run_small(tmp_path, name):
    script, args, rows = BENCHMARK_RUNS[name]
    args = [a.replace("DIR", str(tmp_path)) for a in args]
    proc = subprocess.run([sys.executable, os.path.join(BENCHMARKS, script), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert len(proc.stdout.strip().splitlines()) == 1 + rows  # a header, then the rows
    if name == "time_to_answer":  # every step in one class, the parts within the whole
        with open(tmp_path / "tta" / "time_to_answer.json") as f:
            row = json.load(f)
        classes = ("limited_by_accuracy", "limited_by_dt_max", "limited_by_output", "after_rejection")
        assert sum(row[k] for k in classes) == row["steps"] > 0
        part = row["parts"]["per_rank"][0]
        assert part["other"] >= 0 and part["assembly"] > 0 and part["krylov"] > 0
        assert row["planar"]["dx_min"] == 0.25 and np.isfinite(row["planar"]["V"])
    if name != "fig3-adaptive":
        return
    proc = subprocess.run([sys.executable, os.path.join(BENCHMARKS, "fig3_observables.py"), str(tmp_path / "ad"),
                           "--times", "0.1,7"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "onset" in proc.stdout and "not reached" in proc.stdout and "wall time" in proc.stdout
    # adapt_halo.py: a block of base cells with one halo layer refines as the whole does there
    proc = subprocess.run([sys.executable, os.path.join(BENCHMARKS, "adapt_halo.py"), str(tmp_path / "ad"),
                           "--blocks", "2x2", "--halo", "0,1"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert re.search(r"^\| 1 \| 0 of 4 \|", proc.stdout, re.M), proc.stdout
    # segment.py continues a copy of the run: twice the same stretch, the same numbers
    rows = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, os.path.join(BENCHMARKS, "segment.py"), str(tmp_path / "ad"),
                               "--time", "0.05"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        rows.append(json.loads(proc.stdout))
    assert rows[0]["steps"] > 0 and abs(rows[0]["t"][1] - 0.15) < 1e-9
    assert (rows[0]["x0_mean"], rows[0]["h_max"]) == (rows[1]["x0_mean"], rows[1]["h_max"])


def test_the_state_benchmark_steps_a_renumbered_checkpoint_as_the_original(tmp_path, monkeypatch):
    """schemes.py --state --renumber: the checkpoint of a periodic adaptive run moved to the
    renumbered mesh takes the same step (the same values at the same points, to round-off)."""
    import copy

    from fem_avalanche.solver.assembly import P1System
    from fem_avalanche.solver.timestep import BDF2

    monkeypatch.syspath_prepend(BENCHMARKS)
    spec = importlib.util.spec_from_file_location("schemes", os.path.join(BENCHMARKS, "schemes.py"))
    schemes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(schemes)
    sections = dict(mesh=dict(Lx=60.0, Ly=12.0), initial=dict(x_center=15.0, width=10.0, noise=0.01, seed=2),
                    time=dict(t_end=2.0), output=dict(interval=1.0),
                    adapt=dict(enabled=True, dx_min=0.5, dx_max=2.0, buffer=3.0, interval=3))
    Simulation(config.defaults().updated(**sections)).run(str(tmp_path / "run"))
    sections["time"]["t_end"] = 3.0
    sim = Simulation(config.defaults().updated(**sections))
    start = sim.restore(str(tmp_path / "run")).state
    domain, moved, fields, inflow = schemes.renumbered_start(sim, start)
    assert not np.array_equal(domain.mesh.t, sim.domain.mesh.t)  # RCM starts anew: a new order
    after = []
    for dom, state, u_D in ((sim.domain, start, sim.inflow_values), (domain, moved, inflow)):
        S = P1System(dom, sim.params, sim.cfg.scheme, fields=fields)
        state, _ = BDF2(S, sim.cfg.time, sim.cfg.solver, u_dirichlet=u_D).step(copy.deepcopy(state), 0.05)
        n = dom.ndof
        key = np.lexsort(np.round(np.mod(dom.dof_coords, [[60.0], [12.0]]), 9))  # the dofs by their points
        after.append(np.concatenate([state.u[:n][key], state.u[n:][key]]))
    assert np.abs(after[0] - after[1]).max() < 1e-10


PVPYTHON = __import__("shutil").which("pvpython")


def _pvpython(script, *args):
    """pvpython on an example; under load ParaView may fail to make its X window (SIGABRT): again."""
    X = [] if os.environ.get("DISPLAY") else ["xvfb-run", "-a"]  # Debian's ParaView renders through X
    for attempt in range(3):
        done = subprocess.run([*X, PVPYTHON, os.path.join(EXAMPLES, script), *args], capture_output=True, text=True,
                              timeout=300)
        if done.returncode != 134 and "Signal: SIGABRT" not in done.stderr:  # xvfb-run may report it as 5
            break
        time.sleep(2.0 * (attempt + 1))
    assert done.returncode == 0, done.stderr[-2000:]
    return done


@pytest.mark.skipif(PVPYTHON is None, reason="no pvpython (ParaView)")
def test_paraview_script_draws_any_run_on_its_domain_only(tmp_path):
    """examples/paraview_run.py on a chute with an obstacle: the last frame, drawn; the background
    (outside the chute and in the obstacle) is the script's neutral colour, which no h takes."""
    import matplotlib.image

    out = tmp_path / "own"
    run_example("own_chute.py", "--short", "--out", str(out), cwd=tmp_path)
    png = tmp_path / "run.png"
    done = _pvpython("paraview_run.py", str(out / "run"), str(png))
    assert "h at t = 2" in done.stdout
    img = matplotlib.image.imread(png)[..., :3]
    corner = img[5, 5]  # outside the funnel's banks
    np.testing.assert_allclose(corner, [0.62, 0.70, 0.78], atol=0.02)
    grey = np.abs(img[..., 0] - img[..., 1]) + np.abs(img[..., 1] - img[..., 2]) < 0.01
    assert grey.mean() > 0.2  # the domain, in the grey map


@pytest.mark.skipif(PVPYTHON is None, reason="no pvpython (ParaView)")
def test_paraview_script_draws_three_panels_of_a_run(tmp_path):
    cfg = config.defaults().updated(mesh=dict(Lx=40.0, Ly=8.0, dx=1.0), initial=dict(x_center=10.0, width=8.0),
                                    time=dict(t_end=2.0), output=dict(interval=1.0))
    Simulation(cfg).run(str(tmp_path / "run"))
    out = tmp_path / "fig3.png"
    done = _pvpython("paraview_fig3.py", str(tmp_path / "run"), "--times", "0,1.2,2", "--out", str(out))
    assert "h at t = 0, 1, 2" in done.stdout  # the saved frames nearest the times asked
    assert out.stat().st_size > 10_000
