"""The two members of the soliton family on one deposit (issue 18, item 3)."""
import json
import os

import pytest

from fem_avalanche.config.settings import Parameters
from fem_avalanche.onedim import branches, line_tools, soliton

PARAMS = Parameters()  # the Fig. 3 parameters: alpha 0.14, phi 0.5, delta0 1.16, beta -2
H0 = 2.158  # far ahead of the Fig. 3 avalanche once it runs over its own wake


@pytest.fixture(scope="module")
def members():
    first = soliton.reach(PARAMS, h0=H0, dx=0.25, x_min=None)  # at 0.5 the mass mode is not resolved
    return branches.both_members(first)


def test_both_members_sit_on_the_same_deposit_on_either_side_of_the_fold(members):
    small, large = members.small, members.large
    assert members.error is None and small is not None and large is not None
    assert small.h0 == pytest.approx(H0, rel=1e-9) and large.h0 == pytest.approx(H0, rel=1e-9)
    # the fold of h0(m) lies near m = 60 (docs/solitons.md): one member below, one above
    assert small.m < 50.0 < 80.0 < large.m
    assert large.V > small.V
    assert branches.branch_of(small)[0] == "small" and branches.branch_of(large)[0] == "large"


def test_the_large_member_agrees_with_the_soliton_of_its_mass_reached_another_way(members):
    """Continuation in m from the Fig. 3 anchor (no walk through the fold at fixed h0) lands on
    the same deposit at the large member's mass (to the truncation of the two lines, whose tails
    are cut at 1e-5: 3e-6 in h0)."""
    large = members.large
    other = soliton.reach(PARAMS, m=large.m, dx=0.25, x_min=None)
    assert other.h0 == pytest.approx(H0, rel=1e-4) and other.V == pytest.approx(large.V, rel=1e-4)


def test_mass_mode_is_unstable_below_the_fold_and_stable_above(members):
    assert line_tools.member_of(members.small).lambda_mass_mode > 1e-3
    assert line_tools.member_of(members.large).lambda_mass_mode < -1e-4


def _cli(argv, capsys):
    from fem_avalanche import cli
    code = cli.main(argv)
    return code, capsys.readouterr()


def test_cli_takes_the_large_member_by_default_and_the_small_one_on_request(tmp_path, capsys):
    runs = {}
    for branch in (None, "small"):
        out = str(tmp_path / str(branch))
        code, io = _cli(["soliton", "--h0", str(H0), "--dx", "0.5", "--out", out]
                        + ([] if branch is None else ["--branch", branch]), capsys)
        assert code == 0, io.err
        runs[branch] = json.load(open(os.path.join(out, "soliton.json")))
        assert "small-m member: m = " in io.err and "large-m member: m = " in io.err
    assert runs[None]["branch"] == "large" and runs["small"]["branch"] == "small"
    assert runs[None]["m"] > 80.0 > 50.0 > runs["small"]["m"]
    assert runs[None]["members"]["small"]["m"] == pytest.approx(runs["small"]["m"], rel=1e-9)


def test_cli_refuses_branch_with_a_mass(tmp_path, capsys):
    code, io = _cli(["soliton", "--m", "40", "--branch", "small", "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and "--branch" in io.err and len(io.err.strip().splitlines()) == 1
