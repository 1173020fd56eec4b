"""Sweeps: a family of runs (or soliton / stability computations) from one sweep file.

A sweep file (TOML)::

    [sweep]
    kind = "run"                       # run | soliton | stability | stability-scan
    base = "quickstart.toml"           # kind = "run": a run config, relative to the sweep file
    mode = "product"                   # product (every combination) | zip (in step)
    [set]                              # fixed for every member
    "time.t_end" = 20.0
    [vary]                             # lists, or ranges {start, stop, num}
    "initial.seed" = [0, 1, 2, 3]
    "parameters.phi" = {start = 0.4, stop = 0.6, num = 3}

For ``soliton``, ``stability`` and ``stability-scan`` the keys are the command's arguments
(``alpha``, ``m``, ``q``, ``dx``, ``alpha_range``, ...; ``q`` and ``alpha_range`` as ``"a:b:n"``),
and a member calls ``onedim.line_tools`` as the command does. Each member is an ordinary output
directory ``DIR/members/NAME/`` with its own resolved input (``config.toml``, or ``member.json``
with the call and its arguments), and its ``result.json`` (status, message, extracted
quantities, wall time) once it has ended.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import re
import time
import tomllib
from typing import Any

import numba
import numpy as np

from ..config import fields as fields_mod
from ..config import loader as config
from ..config.ranges import parse_range
from ..config.settings import Parameters
from ..constants import DEAD_A
from ..errors import ArgumentError, AvalancheError, InputError, watch_stop_file
from ..files import CHECKPOINT, write_json
from ..meshing.domain import check_size, from_settings
from ..onedim import line_tools
from ..onedim.stability import StabilityError
from ..runner import checkpoint
from ..runner.analysis import linear_growth_rate
from ..runner.runs import load_run
from ..runner.simulation import Simulation
from ..viz import plots
from . import launch

KINDS = ("run", "soliton", "stability", "stability-scan")
MAX_MEMBERS = 10_000
RESULT = "result.json"
RUN_QUANTITIES = ("front_speed", "onset_time", "growth_rate", "wavelength", "fingers", "died_at", "mass_drift",
                  "steps", "nodes")
QUANTITIES = {"run": RUN_QUANTITIES, "soliton": ("V", "m", "h0", "h_max"),
              "stability": ("q_star", "lambda_star", "V", "m", "h0", "criterion"),
              "stability-scan": ("alpha_c", "alpha_c_reduced")}


class SweepError(InputError):
    """A bad sweep file or member; the message names the member and the key."""


def _values(key: str, spec) -> list:
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"vary.{key}: an empty list")
        return spec
    if isinstance(spec, dict) and set(spec) == {"start", "stop", "num"}:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or not 1 <= num <= MAX_MEMBERS:
            raise SweepError(f"vary.{key}.num must be an integer in [1, {MAX_MEMBERS}], got {num!r}")
        if not all(isinstance(spec[k], (int, float)) and not isinstance(spec[k], bool) for k in ("start", "stop")):
            raise SweepError(f"vary.{key}: start and stop must be numbers, got {spec['start']!r}, {spec['stop']!r}")
        start, stop = float(spec["start"]), float(spec["stop"])
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise SweepError(f"vary.{key}: start and stop must be finite")
        return np.linspace(start, stop, num).tolist()
    raise SweepError(f"vary.{key} must be a list or a table {{start, stop, num}}, got {spec!r}")


def load(path: str) -> dict:
    """The sweep file, read and expanded into members (not yet validated against the model)."""
    if not os.path.isfile(path):
        raise SweepError(f"sweep file not found: {path}")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: not a valid TOML file ({exc})") from None
    except RecursionError:
        raise SweepError(f"{path}: nested too deeply to be a sweep file") from None
    unknown = set(data) - {"sweep", "set", "vary", "base"}
    if unknown:
        raise SweepError(f"{path}: unknown section(s) {sorted(unknown)}; expected [sweep], [set], [vary], [base]")
    sw = data.get("sweep", {})
    bad = set(sw) - {"kind", "base", "mode", "extract", "ranks", "launcher", "python"}
    if bad:
        raise SweepError(f"sweep.{sorted(bad)[0]}: unknown key; expected kind, base, mode, extract, ranks, launcher,"
                         " python")
    kind, mode = sw.get("kind", "run"), sw.get("mode", "product")
    if kind not in KINDS:
        raise SweepError(f"sweep.kind must be one of {KINDS}, got {kind!r}")
    here = os.path.dirname(os.path.abspath(path))
    try:
        job = launch.settings(sw, here, path)
    except InputError as exc:
        raise SweepError(str(exc)) from None
    if job is not None and kind != "run":
        raise SweepError(f"sweep.ranks, sweep.launcher: only run members are MPI jobs, not {kind} ({path})")
    if mode not in ("product", "zip"):
        raise SweepError(f"sweep.mode must be 'product' or 'zip', got {mode!r}")
    base = sw.get("base")
    if kind == "run":
        if not isinstance(base, str):
            raise SweepError("sweep.base must name the run config (a TOML file) when kind = 'run'")
        base = os.path.normpath(os.path.join(here, base))
    else:
        base = data.get("base", {})
    vary = data.get("vary", {})
    if not vary:
        raise SweepError(f"{path}: [vary] names nothing to vary")
    both = sorted(set(vary) & set(data.get("set", {})))
    if both:
        raise SweepError(f"vary.{both[0]}: also in [set]; a key is either set for every member or varied")
    lists = {k: _values(k, v) for k, v in vary.items()}
    if mode == "zip":
        lengths = {len(v) for v in lists.values()}
        if len(lengths) > 1:
            raise SweepError(f"sweep.mode = 'zip' needs lists of one length, got {sorted(lengths)}")
        if max(lengths) > MAX_MEMBERS:
            raise SweepError(f"[vary] gives more than {MAX_MEMBERS} members ({max(lengths)})")
        combos = list(zip(*lists.values()))
    else:
        if math.prod(len(v) for v in lists.values()) > MAX_MEMBERS:
            raise SweepError(f"[vary] gives more than {MAX_MEMBERS} members")
        combos = list(itertools.product(*lists.values()))
    extract = sw.get("extract", list(QUANTITIES[kind]))
    unknown_q = set(extract) - set(QUANTITIES[kind])
    if unknown_q:
        raise SweepError(f"sweep.extract: unknown quantity {sorted(unknown_q)[0]!r}; known: {QUANTITIES[kind]}")
    members = [dict(name=member_name(i, dict(zip(lists, combo))), kind=kind, base=base, launch=job,
                    fixed=dict(data.get("set", {})), varied=dict(zip(lists, combo))) for i, combo in enumerate(combos)]
    return dict(kind=kind, varied=list(lists), extract=list(extract), members=members)


def member_name(index: int, varied: dict) -> str:
    """A member's folder: its index (the order of the sweep file), then its values, as
    ``m0003_seed=1_noise=0.02`` (a key's last part; characters a path should not hold as ``_``)."""
    def value(v):
        return f"{v:g}" if isinstance(v, float) else ",".join(map(value, v)) if isinstance(v, list) else str(v)
    name = f"m{index:04d}" + "".join(f"_{k.split('.')[-1]}={value(v)}" for k, v in varied.items())
    return re.sub(r"[^A-Za-z0-9._=,+-]", "_", name)[:120]


LINE_ARGUMENTS = {"soliton": ("h0", "m", "dx", "tol", "x_min", "dx_front", "branch"),
                  "stability": ("h0", "m", "dx", "tol", "x_min", "dx_front", "branch", "q"),
                  "stability-scan": ("m", "dx", "tol", "x_min", "dx_front", "q", "alpha_range")}
CALLS = {"soliton": "fem_avalanche.soliton", "stability": "fem_avalanche.stability",
         "stability-scan": "fem_avalanche.stability_scan"}
RANGES = {"q": "qs", "alpha_range": "alphas"}  # a sweep file's name -> the library's (values: a:b:n)
NAME_IN_FILE = {v: k for k, v in RANGES.items()}


def _where(member: dict) -> str:
    return f"member {member['name']} ({', '.join(f'{k} = {v}' for k, v in member['varied'].items())})"


def line_call(member: dict) -> tuple[Parameters, dict]:
    """A soliton, stability or stability-scan member's Parameters and the keyword arguments of its
    ``onedim.line_tools`` call, checked as the call itself checks them."""
    args = dict(member["base"], **member["fixed"], **member["varied"])
    names = {f.name for f in dataclasses.fields(Parameters)}
    unknown = sorted(set(args) - names - set(LINE_ARGUMENTS[member["kind"]]))
    if unknown:
        raise SweepError(f"{unknown[0]}: not an argument of a {member['kind']} member; known:"
                         f" {', '.join(sorted(names) + list(LINE_ARGUMENTS[member['kind']]))}")
    kwargs: dict[str, Any] = {}
    values: dict[str, float] = {}
    for k, v in args.items():
        if k in RANGES:
            kwargs[RANGES[k]] = parse_range(str(v), RANGES[k], line_tools.MAX_Q)
        elif k == "branch":
            kwargs[k] = v
        else:
            try:
                number = float(v)
            except (TypeError, ValueError):
                raise SweepError(f"{k} must be a number, got {v!r}") from None
            if not math.isfinite(number):
                raise SweepError(f"{k} must be finite, got {v!r}")
            (values if k in names else kwargs)[k] = number
    params = Parameters(**values)
    line = {k: kwargs[k] for k in ("h0", "m", "dx", "dx_front", "x_min", "branch") if k in kwargs}
    line_tools.check_line(tol=kwargs.get("tol", 1e-3), **line)
    if "qs" in kwargs:
        line_tools.check_wavenumbers(kwargs["qs"])
    if "alphas" in kwargs:
        line_tools.check_values(kwargs["alphas"], "alphas", line_tools.MAX_FAMILY, strict=True)
    if member["kind"] == "stability-scan":
        kwargs.pop("tol", None)
        kwargs.pop("branch", None)
    return params, kwargs


def validate(member: dict):
    """Check a member's input completely, as its own call would, before anything runs."""
    try:
        if member["kind"] == "run":
            cfg = config.load(member["base"], dict(member["fixed"], **member["varied"]))
            m = cfg.mesh
            if m.kind != "file":
                check_size((m.Lx / m.dx + 1) * (m.Ly / (m.dy or m.dx) + 1), "mesh.dx")
                x, y = np.meshgrid(np.linspace(0.0, m.Lx, 41), np.linspace(0.0, m.Ly, 41))
                coords, length = np.array([x.ravel(), y.ravel()]), m.Lx
            else:  # the file is read as the member will read it
                dom = from_settings(m)
                coords, length = dom.dof_coords, float(dom.bbox[1] - dom.bbox[0])
            fields_mod.evaluate(cfg.fields.expressions(), coords)  # where the run would refuse them
            if not 0.0 <= cfg.initial.x_center <= length:
                raise InputError(f"initial.x_center = {cfg.initial.x_center:g} lies outside the mesh (0 to"
                                 f" {length:g} from its left end)")
            if member.get("launch") and member["launch"]["ranks"] > 1 and cfg.solver.backend == "scipy":
                raise InputError("solver.backend = scipy runs one process, and sweep.ranks > 1 asks for MPI jobs")
            return cfg
        return line_call(member)
    except ArgumentError as exc:
        raise SweepError(f"{_where(member)}: {exc.render(lambda n: NAME_IN_FILE.get(n, n))}") from None
    except AvalancheError as exc:
        raise SweepError(f"{_where(member)}: {exc}") from None


STOP = "STOP"  # in a sweep's directory while it stops: its running members save their state and end


def write_result(out: str, result: dict) -> dict:
    write_json(os.path.join(out, RESULT), result)
    return result


def run_member(member: dict, out: str) -> dict:
    """Run one member into ``out`` (restarting it if it was interrupted); its result dict.
    A failure of the computation is recorded in the result, not raised. A member runs on one
    thread: a worker is one core (more threads per member only contend with the other workers)."""

    stop = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(out))), STOP)
    result = dict(name=member["name"], **member["varied"])
    if os.path.exists(stop):  # the sweep is stopping: a member not begun is not begun now (nor recorded)
        return dict(result, status="pending", message="the sweep stopped before it began")
    numba.set_num_threads(1)
    os.makedirs(out, exist_ok=True)
    start = time.perf_counter()
    result.update(status="ok", message="")
    watch_stop_file(stop)
    try:
        if member["kind"] == "run":
            values = _run(member, out)
        else:
            values = _command(member, out)
    except AvalancheError as exc:  # a run stopped by the sweep's STOP file lands here too, saved
        values = {}
        result.update(status="failed", message=str(exc).splitlines()[0][:500])
    finally:
        watch_stop_file(None)
    result.update(values, seconds=time.perf_counter() - start)
    return write_result(out, result)


def _run(member: dict, out: str) -> dict:
    """A run member, continued from its checkpoint if it has one (and only reread if it had ended);
    in this process, or as an MPI job (``launch``)."""
    cfg = validate(member)
    restart = os.path.exists(os.path.join(out, CHECKPOINT))
    if restart and _ended(out, cfg):
        pass  # the run had ended; only its result was lost
    elif member.get("launch"):
        sweep_dir = os.path.dirname(os.path.dirname(os.path.abspath(out)))
        launch.run(member["launch"], member["name"], cfg, out, sweep_dir, os.path.join(sweep_dir, STOP))
    else:  # a member that died before its first checkpoint starts again
        Simulation(cfg).run(out, restart=restart, overwrite=not restart)
    record = load_run(out)
    summary = record.summary()
    return dict(run_quantities(record.diagnostics, record.front), front_speed=summary.front_speed,
                mass_drift=summary.mass_drift, steps=summary.steps, nodes=launch.nodes(out))


def _ended(out: str, cfg) -> bool:
    return float(checkpoint.read(out)["times"][-1]) >= cfg.time.t_end * (1 - 1e-12)


def run_quantities(d: dict, front: dict | None) -> dict:
    """Onset (first t with rms of x0 >= 1 grain), the growth rate of that rms fitted where it lies
    in [0.05, 2] (the linear stage), the dominant wavelength and the finger count at the end.
    If the avalanche stops (max A < DEAD_A), ``died_at`` is that time and the front's quantities
    are nan: the rms of a dying front's x0 grows as it breaks up, which is no fingering."""
    t, rms = d["t"], d["x0_rms"]
    dead = np.flatnonzero(d["A_max"] < DEAD_A)
    if len(dead):
        nan = float("nan")
        return dict(onset_time=nan, growth_rate=nan, wavelength=nan, fingers=0, died_at=float(t[dead[0]]))
    above = np.flatnonzero(rms >= 1.0)
    q = d["x0_q_dominant"][-1] if len(t) else float("nan")
    return dict(onset_time=float(t[above[0]]) if len(above) else float("nan"),
                growth_rate=linear_growth_rate(t, rms),
                wavelength=float(2 * np.pi / q) if q > 0 else float("nan"),
                fingers=int(d["fingers"][-1]) if len(t) else 0, died_at=float("nan"))


def _command(member: dict, out: str) -> dict:
    """A line member: its ``onedim.line_tools`` call, its files as the command writes them, its quantities."""
    params, kwargs = line_call(member)
    with open(os.path.join(out, "member.json"), "w") as f:
        arguments = dict(member["base"], **member["fixed"], **member["varied"])
        json.dump(dict(call=CALLS[member["kind"]], arguments=arguments, **member["varied"]), f, indent=2)
    kind = member["kind"]
    if kind == "soliton":
        rep = line_tools.soliton(params, **kwargs)
        rep.save(out)
        info = rep.record()
    elif kind == "stability":
        srep = line_tools.stability(params, **kwargs)
        srep.save(out)
        plots.dispersion(srep.result, os.path.join(out, "dispersion.png"))
        info = srep.record()
    else:
        scan = line_tools.stability_scan(params, **kwargs)
        scan.save(out)
        plots.alpha_scan(scan, os.path.join(out, "scan.png"))
        if scan.stopped and scan.alpha_c is None:  # the rows are written; the threshold is not found
            raise StabilityError(f"the scan stopped before q* reached 0: {scan.stopped}")
        info = scan.record()
    return {k: info.get(k) for k in QUANTITIES[kind]}


def stale(member: dict, out: str, cfg=None) -> str | None:
    """Why the directory ``out`` holds another input's results than ``member``'s (None: it holds
    none, or this member's): a run's config.toml, a line member's member.json (its call and
    arguments), or the other kind's files. ``cfg``: a run member's config as ``validate`` gave it."""
    run_files = os.path.exists(os.path.join(out, "config.toml"))
    line_file = os.path.join(out, "member.json")
    if member["kind"] == "run":
        if os.path.exists(line_file) and not run_files:
            return "it holds a line member's results (member.json)"
        if not run_files:
            return None
        try:
            saved = config.load_saved(os.path.join(out, "config.toml"))
        except AvalancheError as exc:
            return f"its config.toml is not readable ({exc})"
        diff = saved.restart_differences(cfg if cfg is not None else validate(member))
        return f"it was run with other input ({'; '.join(diff)})" if diff else None
    if run_files:
        return "it holds a run (config.toml)"
    if not os.path.exists(line_file):
        return None
    try:
        with open(line_file) as f:
            read: Any = json.load(f)
    except (OSError, ValueError) as exc:
        return f"its member.json is not readable ({exc})"
    now: dict[str, Any] = dict(call=CALLS[member["kind"]],
                               arguments=dict(member["base"], **member["fixed"], **member["varied"]))
    if not isinstance(read, dict) or read.get("call") != now["call"]:
        return f"it holds another call's results ({read.get('call') if isinstance(read, dict) else read!r})"
    old = read.get("arguments", {})
    changed = sorted(k for k in set(old) | set(now["arguments"]) if old.get(k) != now["arguments"].get(k))
    return f"it was computed with other arguments ({', '.join(changed)})" if changed else None


def read_result(path: str) -> dict | None:
    """A member's result.json, or None if it is missing or not a result (corrupt, not an object):
    the member is then run again."""
    try:
        with open(path) as f:
            result = json.load(f)
    except (OSError, ValueError, RecursionError):
        return None
    return result if isinstance(result, dict) else None


def finished(out: str, member: dict) -> bool:
    """A member whose result says it succeeded is not run again; a run member only if its run
    also reached the sweep's time.t_end (a [set] time.t_end that grew continues it)."""
    result = read_result(os.path.join(out, RESULT))
    if result is None or result.get("status") != "ok":
        return False
    return member["kind"] != "run" or (os.path.exists(os.path.join(out, CHECKPOINT))
                                       and _ended(out, validate(member)))
