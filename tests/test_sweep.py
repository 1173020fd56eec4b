"""Sweeps on a real multi-process Dask cluster: results, resume, failures, a killed worker."""
import csv
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from fem_avalanche import cli
from fem_avalanche.study import sweep

from conftest import EXAMPLES

QUICK = os.path.join(EXAMPLES, "quickstart.toml")
SHORT = {"time.t_end": 2.0, "output.interval": 1.0, "mesh.Lx": 40.0, "initial.x_center": 12.0}


def sweep_file(path, vary, extra_set=None, kind="run", sweep_keys=""):
    lines = ["[sweep]", f'kind = "{kind}"', f'base = "{QUICK}"', *sweep_keys.splitlines(), "[set]"]
    lines += [f'"{k}" = {v!r}' for k, v in dict(SHORT, **(extra_set or {})).items()]
    lines += ["[vary]"] + [f'"{k}" = {v!r}' for k, v in vary.items()]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def summary(out):
    import csv

    def value(v):
        try:
            return float(v)
        except ValueError:
            return v
    with open(os.path.join(out, "summary.csv")) as f:
        return {r["name"]: {k: value(v) for k, v in r.items()} for r in csv.DictReader(f)}


def mtimes(out):
    d = os.path.join(out, "members")
    return {m: os.path.getmtime(os.path.join(d, m, "result.json")) for m in sorted(os.listdir(d))}


def test_quickstart_sweep_resumes_and_reruns_only_what_is_missing(tmp_path, capsys):
    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0, 1], "initial.noise": [0.0, 0.02]})
    out = str(tmp_path / "out")
    assert cli.main(["sweep", path, "--out", out, "--workers", "2"]) == 0
    rows = summary(out)
    # members are named by their values, after their place in the sweep file
    assert sorted(rows) == ["m0000_seed=0_noise=0", "m0001_seed=0_noise=0.02", "m0002_seed=1_noise=0",
                            "m0003_seed=1_noise=0.02"]
    m0, m1, m2, m3 = sorted(rows)
    assert all(r["status"] == "ok" for r in rows.values())
    assert all(abs(r["mass_drift"]) < 1e-12 and r["steps"] > 0 for r in rows.values())
    assert os.path.exists(os.path.join(out, "summary.png"))
    # each member is an ordinary run directory that `fem-avalanche run` reproduces alone
    alone = str(tmp_path / "alone")
    member = os.path.join(out, "members", m3)
    assert cli.main(["run", os.path.join(member, "config.toml"), "--out", alone]) == 0
    np.testing.assert_array_equal(np.load(os.path.join(alone, "checkpoint.npz"))["states"],
                                  np.load(os.path.join(member, "checkpoint.npz"))["states"])
    before = mtimes(out)
    assert cli.main(["sweep", path, "--out", out]) == 0  # all four finished: none runs again
    assert mtimes(out) == before
    import shutil
    shutil.rmtree(os.path.join(out, "members", m1))
    assert cli.main(["sweep", path, "--out", out]) == 0
    after = mtimes(out)
    assert after[m1] > before[m1] and all(after[m] == before[m] for m in before if m != m1)
    assert summary(out)[m1]["front_speed"] == rows[m1]["front_speed"]
    for damaged in (b"[1, 2]", b"{not json"):  # a result that is not one: that member runs again
        with open(os.path.join(out, "members", m2, "result.json"), "wb") as f:
            f.write(damaged)
        assert cli.main(["sweep", path, "--out", out]) == 0
        assert summary(out)[m2]["status"] == "ok"
    # a sweep made when members were m0000, m0001, ...: resumed, its folders are reused, nothing reruns
    os.rename(os.path.join(out, "members", m0), os.path.join(out, "members", "m0000"))
    before = mtimes(out)
    assert cli.main(["sweep", path, "--out", out]) == 0
    assert mtimes(out) == before and summary(out)[m0]["status"] == "ok"


def test_a_bad_value_exits_2_before_any_member_starts(tmp_path, capsys):
    path = sweep_file(tmp_path / "s.toml", {"parameters.alpha": [0.1, -0.2]})
    out = str(tmp_path / "out")
    assert cli.main(["sweep", path, "--out", out]) == 2
    err = capsys.readouterr().err
    assert "m0001_alpha=-0.2" in err and "parameters.alpha" in err and err.count("\n") == 1
    assert not os.path.exists(out)
    bad = tmp_path / "b.toml"
    bad.write_text('[sweep]\nkind = "run"\nbase = "nowhere.toml"\n[vary]\n"initial.seed" = [0]\n')
    assert cli.main(["sweep", str(bad), "--out", out]) == 2 and "nowhere.toml" in capsys.readouterr().err
    with pytest.raises(sweep.SweepError, match="zip"):
        zipped = tmp_path / "z.toml"
        zipped.write_text(f'[sweep]\nbase = "{QUICK}"\nmode = "zip"\n[vary]\n"initial.seed" = [0, 1]\n'
                          '"initial.noise" = [0.0]\n')
        sweep.load(str(zipped))


def refused_up_front(path, out, capsys, culprit):
    """The sweep exits 2 with one line naming culprit, and makes no directory."""
    assert cli.main(["sweep", path, "--out", out]) == 2
    err = capsys.readouterr().err
    assert culprit in err and err.count("\n") == 1, err
    assert not os.path.exists(out)


@pytest.mark.parametrize("kind, launch, culprit", [
    ("run", "ranks = 0", "sweep.ranks"), ("run", "ranks = 2.5", "sweep.ranks"),
    ("run", "ranks = 100000", "sweep.ranks"),
    ("run", 'ranks = 2\nlauncher = "no-such-launcher -n {ranks}"', "sweep.launcher"),
    ("run", 'ranks = 2\nlauncher = "mpirun \'-n"', "sweep.launcher"),
    ("run", 'ranks = 2\npython = "nowhere/python"', "sweep.python"),
    ("soliton", "ranks = 2", "sweep.ranks"),
    ("run", 'ranks = 2\nlauncher = "true"', "solver.backend"),  # with the scipy backend (below)
])
def test_bad_mpi_member_settings_exit_2_naming_the_key(tmp_path, capsys, kind, launch, culprit):
    backend = {"solver.backend": "scipy"} if culprit == "solver.backend" else None
    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0]}, backend, kind=kind, sweep_keys=launch)
    refused_up_front(path, str(tmp_path / "out"), capsys, culprit)


@pytest.mark.parametrize("vary, culprit", [
    ({"fields.phi": ["0.5", "0.5 - x"]}, "fields.phi"),
    ({"initial.x_center": [12.0, 500.0]}, "initial.x_center"),
    ({"mesh.kind": ["rectangle", "file"], "mesh.file": ["", "garbage.msh"]}, "garbage.msh"),
])
def test_a_member_the_run_would_refuse_is_refused_before_any_starts(tmp_path, capsys, vary, culprit):
    """What the run checks when it builds its mesh, fields and stripe is checked up front too."""
    path = sweep_file(tmp_path / "s.toml", vary)
    if "mesh.file" in vary:  # the two keys vary together, and the file is there but not a mesh
        (tmp_path / "garbage.msh").write_text("not a mesh")
        text = open(path).read().replace("[set]", 'mode = "zip"\n[set]')
        open(path, "w").write(text.replace("garbage.msh", str(tmp_path / "garbage.msh")))
    refused_up_front(path, str(tmp_path / "out"), capsys, culprit)


def test_a_failing_member_is_reported_and_the_others_succeed(tmp_path, capsys):
    # Newton limited to one iteration at a tight tolerance: every step of the second member fails,
    # its time step collapses; the first member is an ordinary run.
    path = sweep_file(tmp_path / "s.toml", {"solver.newton_max_iter": [12, 1]},
                      {"solver.newton_tol": 1e-12, "time.dt_min": 1e-3})
    out = str(tmp_path / "out")
    assert cli.main(["sweep", path, "--out", out]) == 1
    rows = summary(out)
    ok, failed = sorted(rows)
    assert ok.startswith("m0000_") and failed.startswith("m0001_")
    assert rows[ok]["status"] == "ok" and rows[failed]["status"] == "failed"
    assert "dt_min" in rows[failed]["message"]
    assert f"failed: {failed}" in capsys.readouterr().out


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scheduler_and_workers_started_by_hand_with_one_worker_killed(tmp_path):
    """The way a cluster is started (dask scheduler, dask worker), on localhost; one worker is
    killed in the middle; the sweep still completes, with the summary of a LocalCluster run."""
    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0, 1, 2, 3]},
                      {"time.t_end": 6.0, "output.interval": 0.5, "initial.noise": 0.01, "solver.linear": "direct"})
    assert cli.main(["sweep", path, "--out", str(tmp_path / "local")]) == 0
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen(dask + ["--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2.0)
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                  "--nworkers", "1", "--no-nanny", "--dashboard-address", ":0"]
        for _ in range(2):
            procs.append(subprocess.Popen(worker, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(3.0)
        out = str(tmp_path / "cluster")
        run = subprocess.Popen([sys.executable, "-m", "fem_avalanche.cli", "sweep", path, "--out", out,
                                "--scheduler", address, "--retries", "3"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ck = os.path.join(out, "members")
        deadline = time.time() + 120
        while time.time() < deadline and not (os.path.isdir(ck) and any(
                os.path.exists(os.path.join(ck, m, "checkpoint.npz")) for m in os.listdir(ck))):
            time.sleep(0.1)
        procs[1].send_signal(signal.SIGKILL)  # a worker dies while it runs a member
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
    finally:
        for p in procs:
            p.kill()
    local, cluster = summary(str(tmp_path / "local")), summary(out)
    assert sorted(local) == sorted(cluster)
    for name in local:
        assert cluster[name]["status"] == "ok"
        for q in ("front_speed", "mass_drift", "steps", "nodes"):
            assert cluster[name][q] == pytest.approx(local[name][q], rel=1e-9, abs=1e-14), (name, q)


def _diagnostics(t, rms, A_max, q=2 * np.pi / 75.0, fingers=6):
    n = len(t)
    return {"t": t, "x0_rms": rms, "A_max": A_max, "x0_q_dominant": np.full(n, q), "fingers": np.full(n, fingers)}


def test_run_quantities_of_a_growing_front_and_of_one_that_dies():
    """rms = 0.01 e^(0.02 t): onset where it reaches 1 (t = ln(100) / 0.02 = 230.3), the rate
    0.02 from the linear stage. A front whose A falls below 1e-2 has stopped: its breaking-up x0
    is not fingering, so it gets died_at and no onset, rate or wavelength."""
    t = np.linspace(0.0, 300.0, 3001)
    alive = sweep.run_quantities(_diagnostics(t, 0.01 * np.exp(0.02 * t), np.full(len(t), 0.9)), {})
    assert alive["onset_time"] == pytest.approx(np.log(100) / 0.02, abs=0.1)
    assert alive["growth_rate"] == pytest.approx(0.02, rel=1e-9)
    assert alive["wavelength"] == pytest.approx(75.0) and alive["fingers"] == 6 and np.isnan(alive["died_at"])
    dying = sweep.run_quantities(_diagnostics(t, 0.01 * np.exp(0.02 * t), 0.9 * np.exp(-t / 40.0), fingers=1), {})
    assert dying["died_at"] == pytest.approx(40.0 * np.log(90.0), abs=0.1)
    assert np.isnan(dying["onset_time"]) and np.isnan(dying["growth_rate"]) and np.isnan(dying["wavelength"])
    assert dying["fingers"] == 0


def test_a_one_at_a_time_sweep_is_drawn_member_by_member(tmp_path):
    """A zip of several keys is no grid: each member is a tick, labelled by what it changes."""
    from fem_avalanche.viz import plots

    varied = ["initial.seed", "parameters.phi"]
    rows = [{"initial.seed": s, "parameters.phi": p, "status": "ok", "fingers": f}
            for s, p, f in ((1, 0.5, 2), (2, 0.5, 2), (1, 0.4, 1))]
    assert plots.member_labels(rows, varied) == ["base", "seed 2", "phi 0.4"]
    path = plots.sweep_summary(rows, varied, ["fingers"], str(tmp_path / "s.png"))
    assert os.path.getsize(path) > 1000
    for r in rows:  # a quantity no member has (nan, or empty in summary.csv) gets no panel
        r.update(growth_rate=float("nan"), wavelength="")
    assert plots.with_data(rows, ["fingers", "growth_rate", "wavelength"]) == ["fingers"]
    plots.sweep_summary(rows, varied, ["fingers", "growth_rate", "wavelength"], str(tmp_path / "t.png"))


def test_the_eta_counts_the_members_that_computed():
    """Three members that only reread finished runs (1 s) and one that ran (500 s): four left on
    two workers are two rounds of 500 s."""
    from fem_avalanche.study.ensemble import _eta

    assert _eta([1.0, 1.0, 1.0, 500.0], left=4, workers=2) == pytest.approx(1000.0)
    assert _eta([], left=3, workers=2) == 0.0


def test_a_soliton_sweep_varying_m_reports_every_member(tmp_path, capsys):
    """A varied value that is also an extracted quantity (m): the summary holds the member's
    result, the sweep ends well and a resume rereads it."""
    path = tmp_path / "m.toml"
    path.write_text('[sweep]\nkind = "soliton"\n[base]\ndx = 0.5\n[vary]\nm = [40.0, 60.0]\n')
    out = str(tmp_path / "s")
    assert cli.main(["sweep", str(path), "--out", out, "--workers", "1"]) == 0
    rows = list(csv.DictReader(open(os.path.join(out, "summary.csv"))))
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert [float(r["m"]) for r in rows] == pytest.approx([40.0, 60.0], rel=1e-6)
    assert float(rows[1]["V"]) > float(rows[0]["V"]) > 0
    assert cli.main(["sweep", str(path), "--out", out, "--workers", "1"]) == 0


def test_a_resumed_sweep_refuses_members_computed_from_other_input(tmp_path, capsys):
    """After the sweep file's values or set keys change, or into another kind's directory, the old
    results are not passed off as the new ones: exit 2 naming the member and the key."""
    out = str(tmp_path / "out")
    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0]})
    assert cli.main(["sweep", path, "--out", out, "--workers", "1"]) == 0
    assert cli.main(["sweep", path, "--out", out, "--workers", "1"]) == 0  # the same input: resumed
    capsys.readouterr()
    before = mtimes(out)
    for changed in (sweep_file(tmp_path / "a.toml", {"initial.seed": [0]}, {"parameters.alpha": 0.12}),
                    sweep_file(tmp_path / "b.toml", {"initial.seed": [0]}, {"initial.width": 12.0})):
        assert cli.main(["sweep", changed, "--out", out]) == 2
        err = capsys.readouterr().err
        assert "m0000" in err and ("parameters.alpha" in err or "initial.width" in err) and err.count("\n") == 1, err
    line = tmp_path / "l.toml"
    line.write_text('[sweep]\nkind = "soliton"\n[set]\ndx = 0.5\n[vary]\nm = [60.0]\n')
    assert cli.main(["sweep", str(line), "--out", out]) == 2 and "not this sweep's" in capsys.readouterr().err
    other = sweep_file(tmp_path / "c.toml", {"initial.seed": [5]})  # another [vary]: other folders
    assert cli.main(["sweep", other, "--out", out]) == 2 and "m0000_seed=0" in capsys.readouterr().err
    assert mtimes(out) == before


@pytest.mark.parametrize("address", ["garbage", "http://host:8786", "tcp://127.0.0.1:99999", "tcp://127.0.0.1:0"])
def test_a_scheduler_address_that_is_not_one_is_refused_at_once(tmp_path, capsys, address):
    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0]})
    assert cli.main(["sweep", path, "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err and err.count("\n") == 1, err
    assert not os.path.exists(tmp_path / "out")


def test_a_scheduler_that_accepts_and_stays_silent_does_not_hang_the_sweep(tmp_path, capsys, monkeypatch):
    import socket
    import threading

    from fem_avalanche.study import ensemble
    monkeypatch.setattr(ensemble, "SCHEDULER_TIMEOUT", 1)
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    held = []
    threading.Thread(target=lambda: held.extend(server.accept() for _ in range(4)), daemon=True).start()
    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0]})
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    assert cli.main(["sweep", path, "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    assert "no Dask scheduler answered" in capsys.readouterr().err
    server.close()


@pytest.mark.parametrize("table, match, head, sets", [
    ('{start = "a", stop = 3, num = 2}', "vary.initial.seed.*numbers", "", ""),
    ("{start = 0, stop = inf, num = 2}", "vary.initial.seed.*finite", "", ""),
    ("{start = 0, stop = 1, num = 0}", "vary.initial.seed.num", "", ""),
    ("{start = 0, stop = 1, num = true}", "vary.initial.seed.num", "", ""),
    (str(list(range(10_001))), "more than 10000 members", 'mode = "zip"\n', ""),
    ("[1, 2]", "vary.initial.seed: also in \\[set\\]", "", '[set]\n"initial.seed" = 3\n')])
def test_a_bad_range_in_a_sweep_file_names_its_key(tmp_path, table, match, head, sets):
    """A bad range, a count that is a boolean, a zip of more members than a product may have,
    and a key both set and varied are refused naming the key, before any member starts."""
    bad = tmp_path / "r.toml"
    bad.write_text(f'[sweep]\nbase = "{QUICK}"\n{head}{sets}[vary]\n"initial.seed" = {table}\n')
    with pytest.raises(sweep.SweepError, match=match):
        sweep.load(str(bad))


@pytest.mark.slow
def test_ctrl_c_stops_a_sweep_whose_members_save_their_state_and_resume(tmp_path):
    """SIGINT to the sweep: exit 1 with one line and no traceback; each running member saved the
    state it had reached (later than its last output) and the same command then finishes them."""
    import signal
    import subprocess
    import sys
    import time

    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0, 1]},
                      {"time.t_end": 60.0, "output.interval": 20.0, "initial.noise": 0.01})
    out = str(tmp_path / "out")
    cmd = [sys.executable, "-m", "fem_avalanche.cli", "sweep", path, "--out", out, "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    diag = [os.path.join(out, "members", m, "diagnostics.csv") for m in ("m0000_seed=0", "m0001_seed=1")]
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all(os.path.exists(d) and len(open(d).readlines()) > 50 for d in diag):
        time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("error: the sweep stopped"), err
    assert not os.path.exists(os.path.join(out, "STOP"))
    for d in diag:
        ck = np.load(os.path.join(os.path.dirname(d), "checkpoint.npz"))
        assert 0 < float(ck["times"][-1]) < 60.0 and float(ck["times"][-1]) % 20.0 != 0.0  # saved at the stop
    assert cli.main(["sweep", path, "--out", out, "--workers", "2"]) == 0
    assert all(r["status"] == "ok" for r in summary(out).values())


@pytest.mark.slow
def test_a_stopped_sweep_begins_none_of_its_queued_members(tmp_path):
    """SIGTERM while the first of four members runs on one worker: the other three are not begun
    (no member builds its mesh only to stop), the running one saves its state, and the sweep ends."""
    import signal
    import subprocess
    import sys
    import time

    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0, 1, 2, 3]},
                      {"time.t_end": 60.0, "output.interval": 20.0})
    out = str(tmp_path / "out")
    proc = subprocess.Popen([sys.executable, "-m", "fem_avalanche.cli", "sweep", path, "--out", out, "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first, deadline = os.path.join(out, "members", "m0000_seed=0", "diagnostics.csv"), time.monotonic() + 120
    while time.monotonic() < deadline and not (os.path.exists(first) and len(open(first).readlines()) > 30):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)  # a hang: the timeout
    assert proc.returncode == 1 and "the sweep stopped" in err, err
    begun = [m for m in sorted(os.listdir(os.path.join(out, "members")))
             if os.path.exists(os.path.join(out, "members", m, "checkpoint.npz"))]
    assert begun == ["m0000_seed=0"], begun


def test_a_sweep_that_varies_a_string_key_reports_every_member(tmp_path):
    """A varied value that is not a number (here the h-equation's mass matrix) is drawn member by
    member and listed as it is in summary.csv, instead of the summary crashing on a float cast."""
    path = sweep_file(tmp_path / "s.toml", {"scheme.mass_h": ["lumped", "consistent"]})
    out = str(tmp_path / "out")
    assert cli.main(["sweep", path, "--out", out, "--workers", "1"]) == 0
    rows = summary(out)
    assert sorted(r["scheme.mass_h"] for r in rows.values()) == ["consistent", "lumped"]
    assert all(r["status"] == "ok" for r in rows.values()) and os.path.getsize(os.path.join(out, "summary.png")) > 1000


def test_a_sweep_whose_t_end_grew_continues_its_members_to_it(tmp_path):
    """[set] time.t_end raised after a sweep ended: resumed, each member continues from its
    checkpoint to the new end (as docs/sweeps.md says), and the summary is the longer runs'."""
    from fem_avalanche.runner import checkpoint

    path = sweep_file(tmp_path / "s.toml", {"initial.seed": [0, 1]})
    out = str(tmp_path / "out")
    assert cli.main(["sweep", path, "--out", out, "--workers", "1"]) == 0
    steps = {k: r["steps"] for k, r in summary(out).items()}
    longer = sweep_file(tmp_path / "s.toml", {"initial.seed": [0, 1]}, {"time.t_end": 3.0})
    assert cli.main(["sweep", longer, "--out", out, "--workers", "1"]) == 0
    rows = summary(out)
    for name, r in rows.items():
        assert r["status"] == "ok" and r["steps"] > steps[name]
        assert float(checkpoint.read(os.path.join(out, "members", name))["times"][-1]) == 3.0
