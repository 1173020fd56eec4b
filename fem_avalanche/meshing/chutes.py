"""Chute geometries, meshed with the gmsh Python API: x downhill from the inflow (x = 0) to the
outflow (x = L), walls elsewhere (banks and obstacles).

    straight    L x W walled chute
    converging  width W narrowing linearly to W - 2 c between x = x1 and x = x2
    cylinder    straight chute with a circular obstacle of radius r at (xo, W / 2)
    wedge       straight chute with a wedge splitter: tip at (xo, W / 2) pointing uphill,
                base of half-width b at xo + d
    curved      banks y = a sin(2 pi x / wavelength) and W + a sin(2 pi x / wavelength)

Every mesh has the physical groups ``inflow``, ``outflow``, ``wall`` (lines) and ``domain``.
Near an obstacle the elements shrink to size / 3 (a gmsh distance field), since the flow
splits there. ``build(name, size, path, **dims)`` writes a .msh file and returns its Domain.
"""
from __future__ import annotations

import math
import os
import tempfile

from ..arguments import checked
from ..errors import ArgumentError
from ..files import atomic_write
from . import domain as mesh_mod
from .domain import MeshError

CHUTES = {
    "straight": dict(L=120.0, W=30.0),
    "converging": dict(L=120.0, W=40.0, c=10.0, x1=50.0, x2=80.0),
    "cylinder": dict(L=120.0, W=40.0, r=5.0, xo=60.0),
    "wedge": dict(L=120.0, W=40.0, xo=55.0, d=15.0, b=8.0),
    "curved": dict(L=120.0, W=30.0, a=6.0, wavelength=120.0),
}
TAGS = ("inflow", "outflow", "wall")


def _outline(name: str, d: dict):
    """Outer boundary points (counter-clockwise) and obstacle polygons or circles."""
    L, W = d["L"], d["W"]
    if name == "straight":
        return [(0, 0), (L, 0), (L, W), (0, W)], []
    if name == "converging":
        c, x1, x2 = d["c"], d["x1"], d["x2"]
        if not (0 < x1 < x2 < L and 0 < 2 * c < W):
            raise MeshError(f"converging chute needs 0 < x1 < x2 < L and 0 < 2c < W, got {d}")
        return [(0, 0), (x1, 0), (x2, c), (L, c), (L, W - c), (x2, W - c), (x1, W), (0, W)], []
    if name == "cylinder":
        r, xo = d["r"], d["xo"]
        if not (0 < r < W / 2 and r < xo < L - r):
            raise MeshError(f"cylinder must fit inside the chute (0 < r < W/2, r < xo < L - r), got {d}")
        return [(0, 0), (L, 0), (L, W), (0, W)], [("circle", (xo, W / 2, r))]
    if name == "wedge":
        xo, dd, b = d["xo"], d["d"], d["b"]
        if not (0 < xo and xo + dd < L and 0 < b < W / 2):
            raise MeshError(f"wedge must fit inside the chute (0 < xo, xo + d < L, 0 < b < W/2), got {d}")
        tip = [(xo, W / 2), (xo + dd, W / 2 - b), (xo + dd, W / 2 + b)]
        return [(0, 0), (L, 0), (L, W), (0, W)], [("polygon", tip)]
    if name == "curved":
        a, lam = d["a"], d["wavelength"]
        if not (0 <= a < W / 2 and lam > 0):
            raise MeshError(f"curved chute needs 0 <= a < W/2 and wavelength > 0, got {d}")
        n = max(8, int(4 * L / lam * 8))
        xs = [L * i / n for i in range(n + 1)]
        low = [(x, a * math.sin(2 * math.pi * x / lam)) for x in xs]
        high = [(x, W + a * math.sin(2 * math.pi * x / lam)) for x in reversed(xs)]
        return ("curved", low, high), []
    raise MeshError(f"unknown chute {name!r}; available: {', '.join(CHUTES)}")


def build(name: str, size: float = 1.0, path: str | None = None, **dims) -> mesh_mod.Domain:
    """Mesh the chute ``name`` with element size ``size`` (dims override CHUTES[name]). One gmsh
    session from outline to file (long on purpose: gmsh's calls in the order gmsh needs them)."""
    if name not in CHUTES:
        raise MeshError(f"unknown chute {name!r}; available: {', '.join(CHUTES)}")
    unknown = set(dims) - set(CHUTES[name])
    if unknown:
        raise MeshError(f"chute {name!r} has no dimension(s) {sorted(unknown)}; it has {sorted(CHUTES[name])}")
    d = dict(CHUTES[name], **dims)
    for k, v in d.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v)) or (v <= 0 and k != "a"):
            raise MeshError(f"chute {name!r}: dimension {k} must be a positive number, got {v!r}")
    if not size > 0:
        raise MeshError(f"mesh size must be > 0, got {size}")
    outer, obstacles = _outline(name, d)
    pts = [p for part in (outer[1:] if outer[0] == "curved" else [outer]) for p in part]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    mesh_mod.check_size(1.2 * (max(xs) - min(xs)) * (max(ys) - min(ys)) / (0.87 * size**2), "size")
    with mesh_mod.gmsh_session() as gmsh:
        gmsh.model.add(name)
        g = gmsh.model.geo
        inflow, outflow, walls = [], [], []
        if outer[0] == "curved":
            _, low, high = outer
            pl = [g.addPoint(x, y, 0) for x, y in low]
            ph = [g.addPoint(x, y, 0) for x, y in high]
            bank_low, bank_high = g.addSpline(pl), g.addSpline(ph)
            out_line, in_line = g.addLine(pl[-1], ph[0]), g.addLine(ph[-1], pl[0])
            loops = [g.addCurveLoop([bank_low, out_line, bank_high, in_line])]
            walls += [bank_low, bank_high]
            inflow.append(in_line)
            outflow.append(out_line)
        else:
            pts = [g.addPoint(x, y, 0) for x, y in outer]
            lines = [g.addLine(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]
            for (xa, _), (xb, _), ln in zip(outer, outer[1:] + outer[:1], lines):
                if xa == xb == 0:
                    inflow.append(ln)
                elif xa == xb == d["L"]:
                    outflow.append(ln)
                else:
                    walls.append(ln)
            loops = [g.addCurveLoop(lines)]
        obstacle_curves = []
        for kind, shape in obstacles:
            if kind == "circle":
                xc, yc, r = shape
                c = g.addPoint(xc, yc, 0)
                q = [g.addPoint(xc + r * math.cos(a), yc + r * math.sin(a), 0)
                     for a in (0, math.pi / 2, math.pi, 1.5 * math.pi)]
                arcs = [g.addCircleArc(q[i], c, q[(i + 1) % 4]) for i in range(4)]
            else:
                q = [g.addPoint(x, y, 0) for x, y in shape]
                arcs = [g.addLine(q[i], q[(i + 1) % len(q)]) for i in range(len(q))]
            loops.append(g.addCurveLoop(arcs))
            obstacle_curves += arcs
        walls += obstacle_curves
        surf = g.addPlaneSurface(loops)
        g.synchronize()
        for tag, curves in (("inflow", inflow), ("outflow", outflow), ("wall", walls)):
            gmsh.model.setPhysicalName(1, gmsh.model.addPhysicalGroup(1, curves), tag)
        gmsh.model.setPhysicalName(2, gmsh.model.addPhysicalGroup(2, [surf]), "domain")
        if obstacle_curves:  # refine where the flow splits: size / 3 within 2 r, size beyond 10
            f = gmsh.model.mesh.field
            dist = f.add("Distance")
            f.setNumbers(dist, "CurvesList", obstacle_curves)
            f.setNumber(dist, "Sampling", 100)
            th = f.add("Threshold")
            f.setNumber(th, "InField", dist)
            for k, v in (("SizeMin", size / 3), ("SizeMax", size), ("DistMin", 2.0), ("DistMax", 10.0)):
                f.setNumber(th, k, v)
            f.setAsBackgroundMesh(th)
            gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        else:
            gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        with tempfile.TemporaryDirectory() as tmp:
            target = os.path.join(tmp, f"{name}.msh")
            gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
            gmsh.write(target)
            dom = load(target, name)
            if path is not None:
                atomic_write(path, lambda t: os.replace(target, t))
    dom.source = f"{name} chute ({', '.join(f'{k} {v:g}' for k, v in d.items())}), size {size:g}"
    return dom


def load(path: str, name: str | None = None) -> mesh_mod.Domain:
    """Read a chute mesh and check it has every tag a chute promises (inflow, outflow, wall)."""
    dom = mesh_mod.load(path)
    missing = [t for t in TAGS if not len(dom.boundaries.get(t, ()))]
    if missing:
        raise MeshError(f"{path}: chute mesh{' ' + repr(name) if name else ''} lacks the boundary tag(s)"
                        f" {missing} (a chute needs {', '.join(TAGS)})")
    return dom


@checked
def mesh(name: str, out: str, size: float = 1.0, overwrite: bool = False, **dims) -> mesh_mod.Domain:
    """Mesh a chute into a gmsh file.

    Parameters
    ----------
    name : one of ``CHUTES``: straight, converging, cylinder, wedge, curved.
    out : the .msh file; an existing one is replaced only with ``overwrite``, once the mesh is made.
    size : the element size (refined to size/3 near obstacles).
    overwrite : replace an existing ``out``.
    dims : dimensions that differ from ``CHUTES[name]`` (e.g. L=200, r=8).

    Returns
    -------
    Domain : the mesh, with its inflow, outflow and wall tags.
    """
    if name not in CHUTES:
        raise ArgumentError("unknown chute {name} = {v!r}; available: {k}", "name", v=name, k=", ".join(CHUTES))
    if not out.endswith(".msh"):
        raise ArgumentError("{out} must be a .msh file, got {v!r}", "out", v=out)
    if os.path.exists(out) and not overwrite:
        raise ArgumentError("{v} exists; use {overwrite} to replace it", "overwrite", v=out)
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise ArgumentError("{out} {v}: no directory {d}", "out", v=out, d=parent)
    return build(name, size, path=out, **dims)
