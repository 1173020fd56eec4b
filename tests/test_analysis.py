"""Front analysis on synthetic fields with known answers."""
import numpy as np
import pytest

from fem_avalanche.meshing import domain as mesh
from fem_avalanche.runner.analysis import FrontAnalysis
from fem_avalanche.solver import model

LX, LY, DX = 60.0, 30.0, 0.5


def ramp(dom, front, width=8.0):
    """A = 1 behind x0(y), falling linearly to 0 over ``width`` around it (periodic in x); 0.1 is crossed 3.2 ahead."""
    x, y = dom.mesh.p
    d = np.mod(x - front(y) + LX / 2, LX) - LX / 2  # distance ahead of the front, wrapped
    return np.clip(0.5 - d / width, 0.0, 1.0)


@pytest.fixture(scope="module")
def dom():
    return mesh.rectangle(LX, LY, DX)


def test_sinusoidal_front_is_located_exactly(dom):
    """Threshold 0.1 sits at x0(y) + 3.2 on the ramp; lines on node rows make it exact."""
    front = lambda y: 30.0 + 2.5 * np.cos(2 * np.pi * 3 * y / LY)
    fa = FrontAnalysis(dom, threshold=0.1, lines=60)
    A = ramp(dom, front)
    x0 = fa.positions(np.full_like(A, 2.0), A)
    np.testing.assert_allclose(x0, front(fa.y) + 3.2, atol=1e-9)
    q, amp = fa.spectrum(x0)
    assert fa.dominant_wavenumber(x0) == pytest.approx(2 * np.pi * 3 / LY)
    assert amp.max() == pytest.approx(2.5, rel=1e-9) and np.sort(amp)[-2] < 1e-9
    assert fa.fingers(x0) == 3


def test_compiled_crossing_search_follows_its_rule(rng):
    """analysis._crossings against the rule written out in numpy, on random lines (ties, zeros,
    lines without a crossing, points outside, cyclic and not)."""
    from fem_avalanche.runner.analysis import _crossings

    def rule(f, xs, inside, periodic, Lx):
        x0 = np.full(len(f), np.nan)
        for j, row in enumerate(f):
            k = int(np.argmax(row))
            order = (k + np.arange(len(row))) % len(row) if periodic else np.arange(k, len(row))
            below = np.flatnonzero(row[order] <= 0)
            if row[k] <= 0 or not len(below) or not inside[j, order[below[0]]]:
                continue
            i0, i1 = order[below[0] - 1], order[below[0]]
            xb = xs[i1] + (Lx if periodic and xs[i1] < xs[i0] else 0.0)
            x0[j] = xs[i0] + row[i0] / (row[i0] - row[i1]) * (xb - xs[i0])
        return x0

    for _ in range(500):
        lines, n = rng.integers(1, 6), rng.integers(2, 30)
        f = np.round(rng.normal(size=(lines, n)) + rng.normal(), int(rng.integers(0, 3)))
        xs, inside = np.sort(rng.random(n)) * 10.0, rng.random((lines, n)) < 0.8
        for periodic in (True, False):
            np.testing.assert_array_equal(_crossings(f, xs, inside, periodic, 10.0),
                                          rule(f, xs, inside, periodic, 10.0))


def test_the_sparse_crossing_search_is_the_dense_one(rng):
    """analysis._sparse_crossings of the samples a distributed run sends (every positive one and
    the one after each, plus any others) against _crossings of the whole lines, and of the lines
    with -1 where nothing was sent."""
    from fem_avalanche.runner.analysis import _crossings, _sparse_crossings

    for _ in range(500):
        lines, n = int(rng.integers(1, 6)), int(rng.integers(2, 30))
        f = np.round(rng.normal(size=(lines, n)) + rng.normal(), int(rng.integers(0, 3)))
        xs, inside = np.sort(rng.random(n)) * 10.0, rng.random((lines, n)) < 0.8
        for periodic in (True, False):
            after = np.roll(f > 0, 1, axis=1)
            if not periodic:
                after[:, 0] = False
            sent = (f > 0) | after | (rng.random((lines, n)) < rng.choice([0.0, 0.3]))
            rows = np.flatnonzero(sent.ravel()).astype(np.int64)
            got = _sparse_crossings(rows, f.ravel()[rows], n, lines, xs, inside, periodic, 10.0)
            np.testing.assert_array_equal(got, _crossings(f, xs, inside, periodic, 10.0))
            np.testing.assert_array_equal(got, _crossings(np.where(sent, f, -1.0), xs, inside, periodic, 10.0))


def test_fingers_of_a_broken_front_are_counted(dom):
    """Three tips, and between two of them no avalanche at all (A = 0 on those lines)."""
    front = lambda y: 30.0 + 2.5 * np.cos(2 * np.pi * 3 * y / LY)
    fa = FrontAnalysis(dom, threshold=0.1, lines=60)
    A = ramp(dom, front)
    y = dom.mesh.p[1]
    A[np.abs(y - LY / 2) < 2.0] = 0.0  # a trough where the front broke
    row, x0 = fa.observe(np.full_like(A, 2.0), A, 2.0)
    assert np.isnan(x0).sum() > 0 and np.isfinite(row["x0_mean"])
    assert row["fingers"] == 3


def test_front_crossing_the_periodic_boundary_is_unwrapped(dom):
    """Front at x = 59 +- 3: part of it lies past x = Lx, i.e. near x = 0..2."""
    front = lambda y: 58.0 + 3.0 * np.sin(2 * np.pi * y / LY)
    fa = FrontAnalysis(dom, threshold=0.1, lines=60)
    A = ramp(dom, front)
    x0 = fa.positions(np.full_like(A, 2.0), A)
    target = front(fa.y) + 3.2
    np.testing.assert_allclose(x0, target + LX * np.round((x0 - target) / LX), atol=1e-9)
    assert np.ptp(x0) == pytest.approx(6.0, abs=1e-6)  # one continuous front, not split at x = Lx
    # and in time: moved on by 4, the front keeps increasing instead of jumping back by Lx
    moved = fa.positions(np.full_like(A, 2.0), ramp(dom, lambda y: front(y) + 4.0))
    np.testing.assert_allclose(moved - x0, 4.0, atol=1e-9)


def test_front_in_h_and_mass_per_width(dom):
    """Front where h - h0 crosses the threshold; m(y) = int (h - h0) dx exactly for P1 data."""
    front = lambda y: 20.0 + 1.5 * np.cos(2 * np.pi * y / LY)
    A = ramp(dom, front)
    h = 2.0 + 3.0 * A
    fa = FrontAnalysis(dom, threshold=0.3, field="h", h0=2.0, lines=60)
    np.testing.assert_allclose(fa.positions(h, A), front(fa.y) + 3.2, atol=1e-9)  # h - h0 = 3 A
    m = fa.mass_per_width(h, 2.0)
    x, _ = dom.mesh.p
    # on each node row the sampled h is the P1 interpolant, so m is the trapezoid of the row
    rows = [np.isclose(dom.mesh.p[1], yj) for yj in fa.y]
    for j in (0, 17, 40):
        xr, hr = x[rows[j]], h[rows[j]]
        o = np.argsort(xr)
        assert m[j] == pytest.approx(np.trapezoid(hr[o] - 2.0, xr[o]), rel=1e-9)


def test_no_front_gives_nan(dom):
    fa = FrontAnalysis(dom, threshold=0.1, lines=10)
    x0 = fa.positions(np.full(dom.mesh.p.shape[1], 2.0), np.zeros(dom.mesh.p.shape[1]))
    assert np.all(np.isnan(x0))


def test_unstructured_mesh_front_within_interpolation_error():
    dom = mesh.gmsh_rectangle(LX, LY, 0.5)
    front = lambda y: 30.0 + 2.0 * np.cos(2 * np.pi * 2 * y / LY)
    fa = FrontAnalysis(dom, threshold=0.1, lines=40)
    A = ramp(dom, front)
    x0 = fa.positions(np.full_like(A, 2.0), A)
    assert np.abs(x0 - front(fa.y) - 3.2).max() < 0.02  # P1 interpolation of the curved front
    assert fa.dominant_wavenumber(x0) == pytest.approx(2 * np.pi * 2 / LY)


def test_analyze_and_render_a_run(tmp_path, capsys):
    """A short 2D run with a modulated stripe: the run's own front columns, the offline analysis of
    its frames, and the pictures. The offline x0 of the last frame equals the in-run one."""
    from fem_avalanche import cli
    from fem_avalanche.runner import analysis
    from fem_avalanche.runner.output import load_front, read_diagnostics
    from fem_avalanche.runner.simulation import Simulation

    from conftest import small_config

    cfg = small_config(mesh=dict(Lx=40.0, Ly=12.0, dx=0.5), initial=dict(x_center=12.0, noise=0.02),
                       time=dict(t_end=4.0, rtol=1e-2, atol=1e-2), output=dict(interval=2.0))
    out = tmp_path / "run"
    Simulation(cfg).run(str(out))
    d = read_diagnostics(str(out / "diagnostics.csv"))
    fr = load_front(str(out))
    assert np.all(np.isfinite(d["x0_mean"])) and np.all(d["x0_rms"] > 0)
    assert fr["x0"].shape == (len(d["t"]) + 1, len(fr["y"]))
    assert cli.main(["analyze", str(out)]) == 0
    frames = np.genfromtxt(out / "front_frames.csv", delimiter=",", names=True)
    np.testing.assert_allclose(frames["t"], [0.0, 2.0, 4.0])
    np.testing.assert_allclose(np.load(out / "front_frames.npz")["x0"][-1], fr["x0"][-1], rtol=1e-12)
    assert cli.main(["render", str(out), "--times", "0,4", "--gif"]) == 0
    for name in ("h_t0.png", "h_t4.png", "front.png", "h.gif"):
        assert (out / name).stat().st_size > 1000, name
    t = np.arange(8.0)
    assert analysis.fit_slope(t, np.exp(0.5 * t), log=True) == pytest.approx(0.5)
    capsys.readouterr()
    assert cli.main(["analyze", str(tmp_path / "nothing")]) == 2
    assert cli.main(["render", str(out), "--times", "a,b"]) == 2
    assert "--times" in capsys.readouterr().err


def test_front_tracker_puts_every_node_row_in_its_own_strip():
    """With one strip per row of nodes (rows at j Ly/ny up to round-off), no strip is empty."""
    from fem_avalanche.runner.analysis import FrontTracker
    from fem_avalanche.solver.assembly import P1System

    dom = mesh.rectangle(20.0, 2 * np.pi / 0.1, 0.5, 2 * np.pi / 0.1 / 32)
    tracker = FrontTracker(dom, P1System(dom, model.Parameters()).mass, strips=32)
    counts = np.bincount(tracker.strip, minlength=32)
    assert np.all(counts == counts[0])


@pytest.mark.parametrize("periodic", ["xy", "y"])
def test_sampling_along_node_rows_equals_point_location(rng, periodic):
    """On an adapted rectangle the lines are chains of mesh edges: interpolation between the
    nodes of each row (``row_sampling_matrix``) gives what locating each point does. Lines off
    the rows, or a mesh whose rows are not edge chains, are left to point location (None)."""
    from fem_avalanche.config.settings import AdaptSettings
    from fem_avalanche.meshing.adapt import Adapter
    from fem_avalanche.runner.sampling import row_sampling_matrix, sampling_matrix

    sides = {} if periodic == "xy" else dict(left="inflow", right="outflow")
    base = mesh.rectangle(LX, LY, 2.0, **sides)
    ad = Adapter(base, AdaptSettings(enabled=True, dx_min=0.5, dx_max=2.0))
    m = base.mesh
    for _ in range(2):
        m = ad.refine(m, rng.random(m.t.shape[1]) < 0.3)
    y = np.arange(15) * 2.0
    xs = np.linspace(0.0, LX, 241)[:-1] if periodic == "xy" else np.linspace(0.0, LX, 241)
    fast = row_sampling_matrix(m, y, xs)
    assert fast is not None
    X, Y = np.meshgrid(xs, y)
    pts = np.array([np.clip(X.ravel(), 1e-12 * LX, LX * (1 - 1e-12)), Y.ravel()])
    f = rng.standard_normal(m.p.shape[1])
    np.testing.assert_allclose(fast @ f, sampling_matrix(m, pts) @ f, rtol=0, atol=1e-12)
    assert row_sampling_matrix(m, y + 0.3, xs) is None  # the lines cross elements
    gm = mesh.gmsh_rectangle(LX, LY, 2.0).mesh
    assert row_sampling_matrix(gm, y, xs) is None


def test_the_growth_rate_is_that_of_the_linear_stage_and_none_without_one():
    """One function for analyze, render and the sweeps: the slope of log rms where 0.05 <= rms <= 2
    (an exponential of rate 0.02 there, saturating after); nan where the rms never leaves the noise."""
    from fem_avalanche.runner.analysis import linear_growth_rate

    t = np.linspace(0.0, 400.0, 401)
    rms = np.minimum(0.01 * np.exp(0.02 * t), 30.0)  # from 0.01 (noise) through the linear stage to fingers
    assert linear_growth_rate(t, rms) == pytest.approx(0.02, rel=1e-9)
    assert np.isnan(linear_growth_rate(t, np.full_like(t, 0.01)))  # a planar front: no rate, not 0
