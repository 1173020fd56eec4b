"""Run configuration: TOML in, validated, with ``section.key=value`` overrides; TOML out.

The sections and their defaults are the dataclasses of ``settings`` (a config names only what it
changes). An unknown section or key, a value of the wrong type, or a value out of range is a
ConfigError naming ``section.key``.
"""
from __future__ import annotations

import dataclasses
import os
import tomllib
from dataclasses import dataclass, field, fields
from typing import Any

from ..errors import ConfigError
from .settings import (
    MAX_FRAMES,
    SCHEMA,
    SECTIONS,
    AdaptSettings,
    AnalysisSettings,
    BoundarySettings,
    FieldSettings,
    Initial,
    MeshSettings,
    OutputSettings,
    Parameters,
    SchemeSettings,
    SolverOptions,
    TimeOptions,
)

__all__ = ["Config", "ConfigError", "load", "load_saved", "defaults", "reference_table", "SCHEMA"]

# What a restart may change; anything else must match the checkpointed run.
RESTART_MUTABLE = {"time": {"t_end", "dt_min", "dt_max", "rtol", "atol"}, "output": {"interval"},
                   "solver": set(SCHEMA["solver"])}


@dataclass(frozen=True)
class Config:
    """A whole run's settings, one validated dataclass per section (``cfg.mesh.dx``).

    Parameters
    ----------
    mesh, parameters, fields, initial, boundary, time, solver, scheme, output, analysis, adapt
        One dataclass per section (``MeshSettings``, ``Parameters``, ...; each defaults to its
        section's defaults). ``updated(section=dict(key=value))`` gives a changed copy.
    """

    mesh: MeshSettings = field(default_factory=MeshSettings)
    parameters: Parameters = field(default_factory=Parameters)
    fields: FieldSettings = field(default_factory=FieldSettings)
    initial: Initial = field(default_factory=Initial)
    boundary: BoundarySettings = field(default_factory=BoundarySettings)
    time: TimeOptions = field(default_factory=TimeOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    scheme: SchemeSettings = field(default_factory=SchemeSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    adapt: AdaptSettings = field(default_factory=AdaptSettings)

    def __post_init__(self):
        if self.mesh.refine and self.adapt.enabled:
            raise ConfigError(f"mesh.refine = {self.mesh.refine}: an adaptive mesh is refined by adapt.dx_min,"
                              " not uniformly; set one of them")
        frames = self.time.t_end / self.output.interval
        if not frames <= MAX_FRAMES:
            raise ConfigError(f"output.interval = {self.output.interval:g} with time.t_end = {self.time.t_end:g}"
                              f" gives {frames:.3g} output frames; at most {MAX_FRAMES}")

    @classmethod
    def from_dict(cls, data: dict) -> Config:
        """From {section: {key: value}} (missing keys take their defaults), checked."""
        for section, entries in data.items():
            if section not in SECTIONS:
                raise ConfigError(f"unknown config section [{section}]; expected one of {list(SECTIONS)}")
            if not isinstance(entries, dict):
                raise ConfigError(f"[{section}] must be a table")
            for key in entries:
                if key not in SCHEMA[section]:
                    raise ConfigError(f"unknown config key {section}.{key}; expected one of {sorted(SCHEMA[section])}")
        sections: dict[str, Any] = {name: sec(**data.get(name, {})) for name, sec in SECTIONS.items()}
        return cls(**sections)

    def to_dict(self) -> dict:
        return {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}

    def updated(self, **sections: dict) -> Config:
        """A copy with some entries changed: ``cfg.updated(mesh=dict(Lx=40), time=dict(t_end=5))``."""
        data = self.to_dict()
        for section, entries in sections.items():
            if section not in SECTIONS:
                raise ConfigError(f"unknown config section [{section}]; expected one of {list(SECTIONS)}")
            data[section].update(entries)
        return Config.from_dict(data)

    def to_toml(self) -> str:
        """The config as TOML (flat tables of str, bool, int, float), as ``load`` reads it."""
        def val(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):
                return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
            return repr(v)
        parts = []
        for section, entries in self.to_dict().items():
            parts.append(f"[{section}]")
            parts += [f"{k} = {val(v)}" for k, v in entries.items()]
            parts.append("")
        return "\n".join(parts)

    def restart_differences(self, new: Config) -> list[str]:
        """Keys that differ between this (checkpointed) config and a restart's, outside RESTART_MUTABLE."""
        old_d, new_d = self.to_dict(), new.to_dict()
        unused = set() if self.scheme.uses_gauss or new.scheme.uses_gauss else {("scheme", "gauss_degree")}
        return [f"{s}.{k}: {old_d[s][k]!r} -> {new_d[s][k]!r}"
                for s, entries in SCHEMA.items() for k in entries
                if k not in RESTART_MUTABLE.get(s, ()) and (s, k) not in unused and old_d[s][k] != new_d[s][k]]


# Keys added after runs were written with them fixed: the value a run's config.toml without the
# key ran with (the lumped scheme before [scheme] existed; the 6-point rule before gauss_degree).
ADDED_KEYS = {"scheme": dict(mass_h="lumped", mass_A="lumped", reaction="nodal", mobility="centroid",
                             gauss_degree=4)}


def load_saved(path: str, overrides=()) -> Config:
    """A run's own config.toml, as ``load``, with each key of ``ADDED_KEYS`` that it lacks taking
    the value the run had, not today's default (so a restart cannot change the scheme silently).

    Parameters
    ----------
    path : str
        The run directory's config.toml.
    overrides : sequence of str, or dict
        As in ``load``.

    Returns
    -------
    Config
    """
    load(path)  # the file's own checks
    with open(path, "rb") as f:
        data = tomllib.load(f)
    older = {f"{s}.{k}": v for s, keys in ADDED_KEYS.items() for k, v in keys.items() if k not in data.get(s, {})}
    given = overrides if isinstance(overrides, dict) else dict(_parse_override(o) for o in overrides)
    return load(path, {**older, **given})


def defaults() -> Config:
    """The config of every default.

    Returns
    -------
    Config
        Every section at its defaults.
    """
    return Config()


def load(path: str | None, overrides=()) -> Config:
    """Read a TOML file (or only defaults if path is None), then apply overrides.

    ``overrides``: ``"section.key=value"`` strings (values are TOML; a bare word is a string),
    or a dict ``{"section.key": value}``.

    Parameters
    ----------
    path : str or None
        The TOML file (None: the defaults).
    overrides : sequence of str, or dict
        Applied after the file, each checked like the file's keys.

    Returns
    -------
    Config
    """
    data: dict = {}
    base = os.getcwd()
    if path is not None:
        if not os.path.isfile(path):
            raise ConfigError(f"config file not found: {path}")
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{path}: nested too deeply to be a config file") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{path}: not a TOML text file (not UTF-8 text)") from None
        except OSError as exc:
            raise ConfigError(f"{path}: cannot be read ({exc.strerror})") from None
        base = os.path.dirname(os.path.abspath(path))
        for section, entries in data.items():
            if not isinstance(entries, dict):
                raise ConfigError(f"[{section}] must be a table")
    items = overrides.items() if isinstance(overrides, dict) else (_parse_override(s) for s in overrides)
    for name, value in items:
        section, _, key = name.partition(".")
        if section not in SECTIONS or not key:
            raise ConfigError(f"unknown config section in the override {name}: [{section}]")
        data.setdefault(section, {})[key] = value
    mesh = data.get("mesh", {})
    if mesh.get("kind") == "file" and isinstance(mesh.get("file"), str) and mesh["file"] \
            and not os.path.isabs(mesh["file"]):
        mesh["file"] = os.path.normpath(os.path.join(base, mesh["file"]))
    cfg = Config.from_dict(data)
    cfg.mesh.check_file()
    return cfg


def _parse_override(item: str):
    if "=" not in item or "." not in item.split("=", 1)[0]:
        raise ConfigError(f"an override must be section.key=value, got {item!r}")
    name, raw = item.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare string
    except RecursionError:
        raise ConfigError(f"{name.strip()}: the value is nested too deeply") from None
    return name.strip(), value


def reference_table() -> str:
    """The configuration reference (a Markdown table), from the section dataclasses."""
    def show(v):
        if isinstance(v, bool):
            return "`true`" if v else "`false`"
        if isinstance(v, str):
            return f'`"{v}"`'
        return f"{v:g}" if isinstance(v, float) else str(v)
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for name, cls in SECTIONS.items():
        rows += [f"| `{name}.{f.name}` | {show(f.default)} | {f.metadata['doc']} |" for f in fields(cls)]
    return "\n".join(rows) + "\n"

