"""Convergence of any run config: the same run at sizes h, h/k1, h/k2, ... and, per observable,
its successive differences, observed order and Richardson limit (no exact solution needed).

    space: fixed mesh  ``mesh.refine`` = log2 k (every triangle into four, a nested family);
           adaptive    ``adapt.dx_min`` / k (the rest of ``[adapt]`` unchanged)
    time:  adaptive    ``time.rtol``, ``atol`` / k^3 and ``dt_init``, ``dt_max`` / k (BDF2's local
                       error is O(dt^3): the steps shrink by about k);
           fixed steps ``time.dt_init`` / k

With values v_k at a constant ratio r of sizes, d_k = v_k - v_{k-1}, the observed order is
p = log(d_{k-1} / d_k) / log r and the Richardson limit v_k + d_k / (r^p - 1).
Observables at ``time.t_end``: the front speed, h_max and the fluidized volume int A dx.
Each level is an ordinary run directory under ``OUT/levels/``; a finished one is read, not
run again, and a stopped one continues.
"""
from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from .. import ranks
from ..config import loader as config_mod
from ..config.loader import Config, ConfigError
from ..errors import ArgumentError
from ..files import CHECKPOINT, CONFIG, atomic_write
from ..progress import duration, report
from ..runner.simulation import Simulation
from .verification import Study, self_rows

LEVELS = (1, 2, 4)
LARGEST = 64  # refinement factor: 4096x the nodes
LEVELS_DIR = "levels"
RESULT = "level.json"  # a finished level's observables, beside its run
QUANTITIES = ("front speed", "h_max", "int A")


def level_configs(cfg: Config, study: str, levels) -> list[Config]:
    """The config of every level (the sizes divided by each of ``levels``), checked."""
    if study not in ("space", "time"):
        raise ArgumentError("{study} of a config must be space or time, got {v!r}", "study", v=study)
    levels = list(levels)
    if len(levels) < 3 or any(not isinstance(k, int) or k < 1 for k in levels):
        raise ArgumentError("{levels}: a config's study needs at least three integer factors >= 1 (for an"
                            " observed order), got {v}", "levels", v=levels)
    ratios = [b / a for a, b in zip(levels, levels[1:])]
    if any(r <= 1 for r in ratios) or any(not math.isclose(r, ratios[0]) for r in ratios):
        raise ArgumentError("{levels} must grow by one constant ratio (Richardson), as 1,2,4; got {v}", "levels",
                            v=levels)
    if levels[-1] > LARGEST:
        raise ArgumentError("{levels}: {v} is too large; at most {k}", "levels", v=levels[-1], k=LARGEST)
    out = []
    for k in levels:
        if study == "space":
            if cfg.initial.noise > 0 and cfg.initial.noise_length == 0:
                raise ConfigError("initial.noise_length: per-dof noise is another field on every mesh; a space"
                                  " study needs lattice noise (set initial.noise_length, e.g. 8) or none")
            if cfg.adapt.enabled:
                out.append(cfg.updated(adapt=dict(dx_min=cfg.adapt.dx_min / k)))
                continue
            if k & (k - 1):
                raise ArgumentError("{levels}: a fixed mesh is refined by halving: powers of 2, got {v}", "levels",
                                    v=k)
            out.append(cfg.updated(mesh=dict(refine=cfg.mesh.refine + int(math.log2(k)))))
        elif cfg.time.adaptive:
            t = cfg.time
            out.append(cfg.updated(time=dict(rtol=t.rtol / k**3, atol=t.atol / k**3, dt_init=t.dt_init / k,
                                              dt_max=t.dt_max / k)))
        else:
            out.append(cfg.updated(time=dict(dt_init=cfg.time.dt_init / k)))
    return out


def _observed(level_dir: str, cfg: Config) -> dict | None:
    """A finished level's observables, if ``level_dir`` holds this level's run finished; None if
    it holds none or a stopped one. A run of another config there is refused, naming a key."""
    if os.path.isfile(os.path.join(level_dir, CONFIG)):
        old, new = config_mod.load_saved(os.path.join(level_dir, CONFIG)).to_dict(), cfg.to_dict()
        changed = [f"{s}.{k}: {old[s][k]!r} -> {new[s][k]!r}" for s in new for k in new[s] if old[s][k] != new[s][k]]
        if changed:  # even a key a restart may change: a level is one config's run, whole
            raise ArgumentError("{out}: {d} holds this study's level run with another config ({c}); {overwrite} runs"
                                " the levels anew, or give another directory", "out", "overwrite", d=level_dir,
                                c=changed[0])
    path = os.path.join(level_dir, RESULT)
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f)


def _run_level(cfg: Config, level_dir: str, overwrite: bool) -> dict:
    found = None if overwrite else _observed(level_dir, cfg)
    if found is not None:
        return found
    sim = Simulation(cfg)
    restart = not overwrite and os.path.isfile(os.path.join(level_dir, CHECKPOINT))
    # a level stopped before its first checkpoint has nothing to continue: its files are replaced
    overwrite = overwrite or (not restart and os.path.isdir(level_dir) and bool(os.listdir(level_dir)))
    start = time.perf_counter()
    s = sim.run(level_dir, restart=restart, overwrite=overwrite)
    S = sim.system
    row = {"front speed": s.front_speed, "h_max": s.h_max, "int A": float(S.mass @ sim.A),
           "nodes": sim.domain.nodes, "steps": s.steps, "seconds": time.perf_counter() - start}
    atomic_write(os.path.join(level_dir, RESULT), _write_json(row))
    return row


def config_study(cfg: Config, study: str, out: str, levels=LEVELS, overwrite: bool = False,
                 name: str = "the config") -> Study:
    """The space or time convergence of the run ``cfg`` (see the module), its levels run into
    ``out/levels/``; returns the table (``Study``: quantity, size relative to the config's, nodes,
    steps, value, diff, order, Richardson limit, seconds)."""
    if ranks.size() > 1:
        raise ArgumentError("{config}: a config's convergence study runs its levels on one process; start it"
                            " without mpirun (each level's run may use mpirun on its own)", "config")
    configs = level_configs(cfg, study, levels)
    dirs = [os.path.join(out, LEVELS_DIR, f"{study}_{k}") for k in levels]
    if not overwrite:  # a level left by another config is refused before any level runs
        for d, c in zip(dirs, configs):
            _observed(d, c)
    # the work of one halving: 4x the nodes (2x on an adaptive mesh, fine at the front only) and
    # 2x the steps; or 2x the steps
    factor = (4 if cfg.adapt.enabled else 8) if study == "space" else 2
    r = levels[1] / levels[0]
    report("level", f"{study} convergence of {name}: {len(levels)} runs at 1/{', 1/'.join(map(str, levels))} of its"
                    f" {'mesh size' if study == 'space' else 'time step'}; each costs about"
                    f" {factor ** math.log2(r):.0f}x the one before (the estimate follows the first)")
    rows: list[dict] = []
    for i, (k, c, level_dir) in enumerate(zip(levels, configs, dirs)):
        rows.append(_run_level(c, level_dir, overwrite))
        # the growth per level: nominal after the first, measured after the second
        grow = (rows[-1]["seconds"] / max(rows[-2]["seconds"], 1e-3) if i else factor ** math.log2(r))
        rest = sum(rows[-1]["seconds"] * grow ** j for j in range(1, len(levels) - i))
        report("level", f"  level 1/{k}: {rows[-1]['nodes']} nodes, {rows[-1]['steps']} steps,"
                        f" {duration(rows[-1]['seconds'])}" + (f"; the rest about {duration(rest)}" if rest else ""),
               row=rows[-1])
    sizes = [1.0 / k for k in levels]
    out_rows = []
    for q in QUANTITIES:
        extra = [dict(nodes=row["nodes"], steps=row["steps"], seconds=row["seconds"]) for row in rows]
        out_rows += self_rows(q, sizes, [float(row[q]) for row in rows], extra)
    what = "mesh size" if study == "space" else "time step"
    st = Study(f"{study} convergence of {name} at t = {cfg.time.t_end:g} ({what} relative to the config's;"
               " successive differences, no exact solution)",
               ["quantity", "size", "nodes", "steps", "value", "diff", "order", "richardson", "seconds"], out_rows)
    st.size_label = f"{what} (relative to the config's)"
    finest = {rr["quantity"]: rr["order"] for rr in out_rows if rr["size"] == sizes[-1]}
    off = [q for q, p in finest.items() if not (np.isfinite(p) and 0.5 < p < 6)]
    if off:  # a difference that grows or changes sign: no asymptotic order, no limit to trust
        st.notes.append(f"not in the asymptotic range: {', '.join(off)} (the differences do not shrink steadily);"
                        " refine further before trusting a limit")
    return st


def _write_json(row: dict):
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(row, f)
    return write
