"""The stability threshold alpha_c(delta0) as a sweep of stability scans, and the map's picture."""
import csv
import json
import os
import subprocess
import sys

import pytest

from fem_avalanche import cli

from conftest import EXAMPLES

SCAN = """[sweep]
kind = "stability-scan"
[base]
m = 102.0
dx = 0.5
x_min = -200.0
q = "0:0.06:13"
alpha_range = "{alphas}"
[vary]
delta0 = [1.15]
"""


def rows(out):
    with open(os.path.join(out, "summary.csv")) as f:
        return list(csv.DictReader(f))


def test_threshold_sweep_brackets_alpha_c_and_agrees_with_the_reduced_theory(tmp_path, capsys):
    path = tmp_path / "th.toml"
    path.write_text(SCAN.format(alphas="0.0125:0.02:4"))
    out = str(tmp_path / "th")
    assert cli.main(["sweep", str(path), "--out", out, "--workers", "1"]) == 0
    (row,) = rows(out)
    assert row["status"] == "ok"
    alpha_c, reduced = float(row["alpha_c"]), float(row["alpha_c_reduced"])
    # q* -> 0 between the scanned alphas (docs/stability.md: 0.0132 at dx 0.5), and the reduced
    # theory's criterion 2 V_h zeta1 / V = 1, computed from the soliton's family, lands close by
    assert 0.0125 < alpha_c < 0.015
    assert reduced == pytest.approx(alpha_c, rel=0.05)
    scan = json.load(open(os.path.join(out, "members", row["name"], "scan.json")))
    assert scan["alpha_c"] == pytest.approx(alpha_c, rel=1e-12) and scan["stopped"] is None

    # the map's picture: q* over (alpha, delta0) from a map sweep's summary, with this threshold
    grid = tmp_path / "map"
    grid.mkdir()
    with open(grid / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["name", "alpha", "delta0", "status", "q_star"])
        w.writeheader()
        for i, (a, d, q) in enumerate([(0.02, 1.1, 0.005), (0.04, 1.1, 0.03), (0.02, 1.2, 0.004), (0.04, 1.2, 0.02)]):
            w.writerow(dict(name=f"m{i:04d}", alpha=a, delta0=d, status="ok", q_star=q))
    proc = subprocess.run([sys.executable, os.path.join(EXAMPLES, "stability_map_plot.py"), str(grid), out],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"delta0 = 1.15: alpha_c = {row['alpha_c']}" in proc.stdout
    assert os.path.getsize(grid / "stability_map.png") > 1000


def test_a_bad_alpha_range_exits_2_before_any_member_starts(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(SCAN.format(alphas="-0.01:0.02:4"))
    out = str(tmp_path / "bad")
    assert cli.main(["sweep", str(path), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "m0000" in err and "alpha_range" in err and err.count("\n") == 1
    assert not os.path.exists(out)
