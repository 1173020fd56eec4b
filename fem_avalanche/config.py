"""Run configuration: TOML in, validated, with ``section.key=value`` overrides; TOML out.

Every key has a default (so a config names only what it changes); an unknown section or key,
a value of the wrong type, or a value out of range is a ConfigError naming ``section.key``.
"""
from __future__ import annotations

import copy
import math
import os
import tomllib


class ConfigError(ValueError):
    pass


MESH_KINDS = ("rectangle", "unstructured", "file")
SIDE_VALUES = ("periodic", "wall", "inflow", "outflow")

SCHEMA = {
    "mesh": {
        "kind": "rectangle",  # structured rectangle | unstructured (gmsh) rectangle | file
        "Lx": 200.0, "Ly": 10.0,
        "dx": 0.5,  # element size (rectangle: x spacing; unstructured: gmsh size)
        "dy": 0.0,  # rectangle y spacing; 0 means dx
        "left": "periodic", "right": "periodic", "bottom": "periodic", "top": "periodic",
        "file": "",  # kind = "file": a mesh meshio reads (gmsh physical names give the tags)
        "periodic": "",  # kind = "file": directions whose bounding-box sides are identified
    },
    "parameters": {"alpha": 0.14, "phi": 0.5, "delta0": 1.16, "beta": -2.0},
    # a varying inclination: expressions of x, y that replace parameters.phi / delta0 ("" = constant)
    "fields": {"phi": "", "delta0": ""},
    "initial": {"h0": 2.285, "dh": 2.0, "width": 20.0, "x_center": 20.0, "A0": 1.0, "edge": 1.0,
                "noise": 0.0, "seed": 0},
    "boundary": {"h_in": 0.0},  # inflow thickness; 0 means initial.h0
    "time": {"t_end": 100.0, "dt_init": 1e-2, "dt_min": 1e-7, "dt_max": 5.0,
             "rtol": 1e-3, "atol": 1e-3, "adaptive": True, "max_growth": 2.0},
    "solver": {"linear": "auto", "direct_max_dofs": 60000, "krylov_rtol": 1e-9,
               "krylov_maxiter": 400, "newton_tol": 1e-6, "newton_max_iter": 12,
               "clip_negative_A": True, "amg_reuse_steps": 10},
    "output": {"interval": 10.0},
    # the leading edge x0(y): where A (or h - h0) falls below the threshold; lines 0 = automatic
    "analysis": {"front_field": "A", "front_threshold": 0.1, "lines": 0},
}

# What a restart may change; anything else must match the checkpointed run.
RESTART_MUTABLE = {"time": {"t_end", "dt_min", "dt_max", "rtol", "atol"}, "output": {"interval"},
                   "solver": set(SCHEMA["solver"])}


def defaults() -> dict:
    return copy.deepcopy(SCHEMA)


def load(path: str | None, overrides: list[str] = ()) -> dict:
    """Read a TOML file (or only defaults if path is None), apply ``section.key=value``."""
    cfg = defaults()
    base = os.getcwd()
    if path is not None:
        if not os.path.isfile(path):
            raise ConfigError(f"config file not found: {path}")
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
        base = os.path.dirname(os.path.abspath(path))
        for section, entries in data.items():
            if section not in SCHEMA:
                raise ConfigError(f"unknown config section [{section}]; expected one of {list(SCHEMA)}")
            if not isinstance(entries, dict):
                raise ConfigError(f"[{section}] must be a table")
            for key, value in entries.items():
                _set(cfg, section, key, value)
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set expects section.key=value, got {item!r}")
        name, raw = item.split("=", 1)
        section, key = name.strip().split(".", 1)
        if section not in SCHEMA:
            raise ConfigError(f"unknown config section in --set {name}: [{section}]")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare string
        _set(cfg, section, key, value)
    if cfg["mesh"]["kind"] == "file" and cfg["mesh"]["file"] and not os.path.isabs(cfg["mesh"]["file"]):
        cfg["mesh"]["file"] = os.path.normpath(os.path.join(base, cfg["mesh"]["file"]))
    validate(cfg)
    return cfg


def _set(cfg, section, key, value):
    if key not in SCHEMA[section]:
        raise ConfigError(f"unknown config key {section}.{key}; expected one of {sorted(SCHEMA[section])}")
    default = SCHEMA[section][key]
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    else:
        ok = isinstance(value, str)
    if not ok:
        raise ConfigError(f"{section}.{key} must be of type {type(default).__name__}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{section}.{key} must be finite, got {value!r}")
    cfg[section][key] = value


def _require(cond, key, msg):
    if not cond:
        raise ConfigError(f"{key} {msg}")


def validate(cfg: dict) -> None:
    """Range checks that need no mesh: each failure names its key."""
    m, t, s, o = (cfg[k] for k in ("mesh", "time", "solver", "output"))
    _require(m["kind"] in MESH_KINDS, "mesh.kind", f"must be one of {MESH_KINDS}, got {m['kind']!r}")
    if m["kind"] == "file":
        _require(m["file"], "mesh.file", "must name a mesh file when mesh.kind = 'file'")
        _require(os.path.isfile(m["file"]), "mesh.file", f"not found: {m['file']}")
    else:
        for k in ("Lx", "Ly", "dx"):
            _require(m[k] > 0, f"mesh.{k}", f"must be > 0, got {m[k]}")
        _require(m["dy"] >= 0, "mesh.dy", f"must be >= 0 (0 means dx), got {m['dy']}")
        for side in ("left", "right", "bottom", "top"):
            _require(m[side] in SIDE_VALUES, f"mesh.{side}", f"must be one of {SIDE_VALUES}, got {m[side]!r}")
    # parameters and the initial state validate themselves (messages name section.key)
    from .initial import Initial
    from .model import Parameters
    for section, cls in (("parameters", Parameters), ("initial", Initial)):
        try:
            cls(**cfg[section])
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    from .fields import FieldError, compile_expression
    for name, text in cfg["fields"].items():
        if text:
            try:
                compile_expression(text, f"fields.{name}")
            except FieldError as exc:
                raise ConfigError(str(exc)) from None
    _require(cfg["boundary"]["h_in"] >= 0, "boundary.h_in", f"must be >= 0 (0 means initial.h0), got {cfg['boundary']['h_in']}")
    _require(t["t_end"] > 0, "time.t_end", f"must be > 0, got {t['t_end']}")
    for k in ("dt_init", "dt_min", "dt_max", "rtol", "atol"):
        _require(t[k] > 0, f"time.{k}", f"must be > 0, got {t[k]}")
    _require(t["dt_min"] <= t["dt_init"] <= t["dt_max"], "time.dt_init",
             f"must lie in [dt_min, dt_max] = [{t['dt_min']}, {t['dt_max']}], got {t['dt_init']}")
    _require(1.0 < t["max_growth"] < 1.0 + math.sqrt(2.0), "time.max_growth",
             f"must be in (1, 1 + sqrt 2) for BDF2 stability, got {t['max_growth']}")
    _require(s["linear"] in ("auto", "direct", "amg"), "solver.linear", f"must be auto, direct or amg, got {s['linear']!r}")
    for k in ("krylov_rtol", "newton_tol"):
        _require(s[k] > 0, f"solver.{k}", f"must be > 0, got {s[k]}")
    for k in ("krylov_maxiter", "newton_max_iter", "direct_max_dofs", "amg_reuse_steps"):
        _require(s[k] >= 1, f"solver.{k}", f"must be >= 1, got {s[k]}")
    _require(o["interval"] > 0, "output.interval", f"must be > 0, got {o['interval']}")
    a = cfg["analysis"]
    _require(a["front_field"] in ("A", "h"), "analysis.front_field", f"must be 'A' or 'h', got {a['front_field']!r}")
    _require(a["front_threshold"] > 0, "analysis.front_threshold", f"must be > 0, got {a['front_threshold']}")
    _require(a["lines"] >= 0, "analysis.lines", f"must be >= 0 (0: automatic), got {a['lines']}")


def restart_differences(old: dict, new: dict) -> list[str]:
    """Keys that differ between a checkpointed config and a restart's, outside RESTART_MUTABLE."""
    diff = []
    for section, entries in SCHEMA.items():
        for key in entries:
            if key in RESTART_MUTABLE.get(section, ()):
                continue
            if old.get(section, {}).get(key) != new[section][key]:
                diff.append(f"{section}.{key}: {old.get(section, {}).get(key)!r} -> {new[section][key]!r}")
    return diff


def to_toml(cfg: dict) -> str:
    """Serialise a config (flat tables of str, bool, int, float) as TOML."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return repr(v)
    parts = []
    for section, entries in cfg.items():
        parts.append(f"[{section}]")
        parts += [f"{k} = {val(v)}" for k, v in entries.items()]
        parts.append("")
    return "\n".join(parts)
