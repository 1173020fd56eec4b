"""Studies in one call: ``convergence`` (observed orders) and ``sweep`` (a family on Dask)."""
from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .. import ranks
from ..arguments import checked
from ..config import loader as config_mod
from ..config.loader import Config
from ..config.settings import SchemeSettings
from ..errors import ArgumentError
from ..files import CHECKPOINT, CONFIG, LOCK, PVD, prepare_out, write_csv, writing
from ..progress import report
from ..viz import plots
from . import ensemble, refinement, verification
from . import sweep as sweep_mod
from .verification import Study

STUDIES = ("space", "time", "self")
MESHES = verification.MMS_MESHES
LARGEST = {"space": 2048, "time": 100_000}  # cells per side (4 M nodes), or steps
SELF_MINUTES = 3  # the self study's wall time on one core here (measured: docs/verification.md)
CONVERGENCE_FILES = ("convergence.csv", "convergence.png")
MAX_WORKERS = 256  # processes of a LocalCluster (a cluster's own workers: --scheduler)
SCHEDULER_ADDRESS = re.compile(r"(tcp|tls)://[A-Za-z0-9._\-\[\]:]+:[0-9]{1,5}")
SWEEP_FILES = ("summary.csv", "summary.png")


def check_convergence(study: str, mesh: str | None = None, levels=None) -> None:
    if study not in STUDIES:
        raise ArgumentError("{study} must be one of space, time, self, got {v!r}", "study", v=study)
    if mesh is not None and mesh not in MESHES:
        raise ArgumentError("{mesh} must be one of structured, unstructured, walled, got {v!r}", "mesh", v=mesh)
    if study == "self":
        if levels or mesh:
            raise ArgumentError("{levels} and {mesh} apply to a space or time study, not self", "levels", "mesh")
        return
    if levels is None:
        return
    name = "levels" if study == "space" else "steps"
    levels = list(levels)
    if len(levels) < 2 or any(not v > 0 for v in levels) or any(b <= a for a, b in zip(levels, levels[1:])):
        raise ArgumentError("{" + name + "} needs at least two increasing positive values, got {v}", name, v=levels)
    if levels[-1] > LARGEST[study]:
        raise ArgumentError("{" + name + "}: {v} is too large for this study; at most {k}", name, v=levels[-1],
                            k=LARGEST[study])
    if study == "space" and (mesh or "structured") == "unstructured":
        bad = [n for n in levels if n < 8 or n & (n - 1)]
        if bad:
            raise ArgumentError("{levels}: on an unstructured mesh, levels must be 8 times a power of 2"
                                " (8, 16, 32, ...), got {v}", "levels", v=bad)


@checked
def convergence(study: str, out: str | None = None, mesh: str | None = None, levels=None,
                overwrite: bool = False, scheme: SchemeSettings | None = None,
                config: str | Config | None = None, overrides: Sequence[str] = ()) -> Study:
    """A verification study and its observed orders of convergence.

    Parameters
    ----------
    study : "space" (the manufactured solution on meshes of 8, 16, 32, 64 cells per side),
        "time" (fixed steps 4, 8, 16, 32 to t = 1 on one mesh) or "self" (successive
        refinements of the soliton's speed and a 2D run's centroid, no exact solution).
    out : a directory for convergence.csv and convergence.png (none: nothing is written; a
        config's study needs one, for its levels' runs).
    mesh : space and time: "structured" (periodic, default), "unstructured" (periodic gmsh,
        refined uniformly) or "walled" (four walls).
    levels : space: cells per side; time: steps to t = 1; with ``config``: the factors its mesh
        size or time step is divided by (default 1, 2, 4).
    scheme : the rules (``SchemeSettings``; default: the default scheme) of a space or time study.
    overwrite : replace the convergence.csv and convergence.png of an earlier study in ``out``
        (with ``config``: and its levels' runs).
    config : a run config (a TOML path, or a ``Config``): "space" or "time" convergence of that
        run, by successive refinements (``study.refinement``).
    overrides : with a config file: "section.key=value" entries, as ``run --set``.

    Returns
    -------
    Study : its ``rows``, ``finest_orders()`` and ``table()``.
    """
    if config is not None:
        return _config_convergence(study, config, overrides, out, mesh, levels, overwrite, scheme)
    if overrides:
        raise ArgumentError("{overrides} apply to a config's study: give {config}", "overrides", "config")
    check_convergence(study, mesh, levels)
    if study == "self" and scheme not in (None, SchemeSettings()):
        raise ArgumentError("{scheme} applies to a space or time study, not self", "scheme")
    if out is not None:
        ranks.on_root(prepare_out, out, False, overwrite, CONVERGENCE_FILES, remove=False)  # both rewritten whole
    kind = mesh or "structured"
    given: dict[str, Any] = {"levels" if study == "space" else "steps": list(levels)} if levels else {}
    if study == "self":  # minutes, not seconds: said before the work
        report("level", f"self-convergence: the soliton's speed and a 2D run on three meshes each, about"
                        f" {SELF_MINUTES:g} minutes here (docs/verification.md)")
    with writing(out) if out is not None else contextlib.nullcontext():
        if study == "space":
            st = verification.space_study(kind, scheme=scheme, **given)
        elif study == "time":
            st = verification.time_study(kind=kind, scheme=scheme, **given)
        else:
            st = verification.self_study()
        if out is not None:
            write_csv(os.path.join(out, "convergence.csv"), st.rows, st.columns)
            plots.convergence(st, os.path.join(out, "convergence.png"))
    return st


def _config_convergence(study, config, overrides, out, mesh, levels, overwrite, scheme) -> Study:
    for given, arg in ((mesh is not None, "mesh"), (scheme not in (None, SchemeSettings()), "scheme")):
        if given:
            raise ArgumentError("{" + arg + "} applies to the shipped studies; a config's mesh and scheme are its own"
                                " (set them with overrides)", arg)
    if not out:
        raise ArgumentError("{out}: a config's study writes its levels' runs there: give a directory", "out")
    if isinstance(config, Config):
        if overrides:
            raise ArgumentError("{overrides} apply to a config file; change a Config with its updated()", "overrides")
        cfg, name = config, "the config"
    else:
        cfg, name = config_mod.load(config, overrides), os.path.basename(config)
    levels = list(levels) if levels else list(refinement.LEVELS)
    refinement.level_configs(cfg, study, levels)  # every level checked before a file is touched
    present = set(os.listdir(out)) - {LOCK} if os.path.isdir(out) else set()
    foreign = sorted(present - {refinement.LEVELS_DIR, *CONVERGENCE_FILES})
    if foreign or (os.path.exists(out) and not os.path.isdir(out)):  # a study continues in its own folder only
        raise ArgumentError("{out} {v} holds {f}, not a config's study; choose another directory", "out", v=out,
                            f=foreign[0] if foreign else "a file")
    with writing(out):
        st = refinement.config_study(cfg, study, out, levels, overwrite=overwrite, name=name)
        write_csv(os.path.join(out, "convergence.csv"), st.rows, st.columns)
        plots.convergence(st, os.path.join(out, "convergence.png"))
    return st


@dataclass
class SweepReport:
    """A sweep's members: ``rows`` of summary.csv (name, the varied values, status, the extracted
    quantities, seconds, message); ``failed`` those whose status is not ok.

    Attributes
    ----------
    kind : str
        The members' kind (``run``, ``soliton``, ``stability``, ``stability-scan``).
    varied : list of str
        The varied keys.
    extract : list of str
        The quantities extracted per member.
    rows : list of dict
        summary.csv's rows.
    """
    kind: str
    varied: list[str]
    extract: list[str]
    rows: list[dict]

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] != "ok"]


@checked
def sweep(path: str, out: str, workers: int = 2, scheduler: str | None = None, retries: int = 2) -> SweepReport:
    """Every member of a sweep file, on Dask.

    Parameters
    ----------
    path : the sweep file (TOML; ``study.sweep``'s docstring and docs/sweeps.md).
    out : the sweep's directory: members/NAME/ (each an ordinary output directory), summary.csv
        (rewritten after every member), summary.png.
    workers : processes of a LocalCluster on this machine (ignored with ``scheduler``).
    scheduler : the address of a running Dask scheduler (e.g. tcp://host:8786) instead.
    retries : times a member is run again when its worker dies.

    Members that ended well are not run again; the others continue from their checkpoints. Every
    member is checked before any starts. Progress: a ``member`` event per member.

    Returns
    -------
    SweepReport : the summary's rows; ``failed`` those that did not end well.
    """
    if not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise ArgumentError("{workers} must be an integer in [1, {k}], got {v!r}", "workers", k=MAX_WORKERS,
                            v=workers)
    if not isinstance(retries, int) or retries < 0:
        raise ArgumentError("{retries} must be >= 0, got {v!r}", "retries", v=retries)
    if not out:
        raise ArgumentError("{out} must name a directory", "out")
    if scheduler is not None and not SCHEDULER_ADDRESS.fullmatch(scheduler):
        raise ArgumentError("{scheduler} must be a Dask scheduler's address PROTOCOL://HOST:PORT (tcp, tls),"
                            " got {v!r}", "scheduler", v=scheduler)
    if scheduler is not None and not 0 < int(scheduler.rsplit(":", 1)[1]) < 65536:
        raise ArgumentError("{scheduler}: the port must be in [1, 65535], got {v!r}", "scheduler", v=scheduler)
    spec = sweep_mod.load(path)
    ran = [n for n in (CONFIG, CHECKPOINT, PVD) if os.path.exists(os.path.join(out, n))]
    if ran:  # a sweep's members go to out/members; a run's folder is no sweep's
        raise ArgumentError("{out} {v} holds a run ({f}), not a sweep; give the sweep a directory of its own", "out",
                            v=out, f=ran[0])
    for member in spec["members"]:  # every member checked before any work is spent
        checked = sweep_mod.validate(member)
        why = sweep_mod.stale(member, ensemble.member_dir(out, member), checked if member["kind"] == "run" else None)
        if why:
            raise sweep_mod.SweepError(f"{ensemble.member_dir(out, member)}: {why}; the sweep file or its base"
                                       " changed since: give another output directory (or delete that member)")
    folders = os.path.join(out, ensemble.MEMBERS)
    ours = {os.path.basename(ensemble.member_dir(out, m)) for m in spec["members"]}
    foreign = sorted(set(os.listdir(folders)) - ours) if os.path.isdir(folders) else []
    if foreign:  # members are named by their values: another [vary] leaves other folders
        raise sweep_mod.SweepError(f"{folders} holds members that are not this sweep's ({', '.join(foreign[:3])}"
                                   f"{', ...' if len(foreign) > 3 else ''}): another sweep's, or this one's before its"
                                   " file changed; give another output directory")
    with writing(out):
        os.makedirs(folders, exist_ok=True)
        report("member", f"sweep: {len(spec['members'])} {spec['kind']} members varying {', '.join(spec['varied'])}"
                         f" on {scheduler or f'a LocalCluster of {workers} processes'}",
               done=0, running=0, failed=0, total=len(spec["members"]), eta=None)
        rows = ensemble.run(spec, out, workers=workers, scheduler=scheduler, retries=retries)
        plots.sweep_summary(rows, spec["varied"], spec["extract"], os.path.join(out, "summary.png"))
    return SweepReport(spec["kind"], spec["varied"], spec["extract"], rows)
