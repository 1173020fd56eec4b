"""The run's settings: one frozen dataclass per config section, the single source of truth.

Each field carries its default and a one-line ``doc`` (the configuration reference in
``docs/user-guide.md`` is generated from them, and a test checks that it is). Each class checks
its own ranges in ``__post_init__``; a failure is a ``ConfigError`` naming ``section.key``.
"""
from __future__ import annotations

import math
import os
from dataclasses import MISSING, dataclass, field, fields

import numpy as np

from ..constants import H0
from ..errors import ConfigError
from ..progress import warn
from .fields import FieldError, compile_expression

__all__ = ["MeshSettings", "Parameters", "FieldSettings", "Initial", "BoundarySettings", "TimeOptions",
           "SolverOptions", "SchemeSettings", "OutputSettings", "AnalysisSettings", "AdaptSettings"]

MESH_KINDS = ("rectangle", "unstructured", "file")
MASS_MATRICES = ("lumped", "consistent")
MAX_THICKNESS = 1e4  # grains: h^3 of the mobility stays far from overflow (the paper's layers: 2-8)
REACTION_RULES = ("nodal", "gauss")
MOBILITY_RULES = ("centroid", "gauss")
GAUSS_DEGREES = {2: 3, 4: 6, 6: 12}  # degree: points of scikit-fem's triangle rule (all weights positive)
MAX_FRAMES = 100_000  # output frames of one run
MAX_STEPS = 1e8  # steps of one run at the largest step dt_max: t_end is bounded by it
MAX_LINES = 100_000  # sampling lines of the front analysis
MAX_ADAPT_NODES = 20_000_000  # nodes of an adaptive mesh
SIDE_VALUES = ("periodic", "wall", "inflow", "outflow")


def doc(default, text: str):
    """A dataclass field with its default and its line in the configuration reference."""
    return field(default=default, metadata={"doc": text})


def _require(cond, key, msg):
    if not cond:
        raise ConfigError(f"{key} {msg}")


class _Section:
    """Type checks shared by every section: each value has the type of its default, and is finite."""

    section = ""

    def _check_types(self):
        for f in fields(self):
            value, default, key = getattr(self, f.name), f.default, f"{self.section}.{f.name}"
            if isinstance(default, bool):
                ok = isinstance(value, bool)
            elif isinstance(default, int):
                ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
            elif isinstance(default, float):
                ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
                if ok:
                    object.__setattr__(self, f.name, float(value))
                    _require(math.isfinite(value), key, f"must be finite, got {value!r}")
            else:
                ok = isinstance(value, str)
            _require(ok, key, f"must be of type {type(default).__name__}, got {value!r}")

    def __post_init__(self):
        self._check_types()
        self.check()

    def check(self):
        pass


MAX_REFINE = 8  # each one quadruples the nodes; the mesh's size is checked before refining


@dataclass(frozen=True)
class MeshSettings(_Section):
    section = "mesh"
    kind: str = doc("rectangle", "`rectangle` (structured right triangles, non-obtuse), `unstructured`"
                                 " (gmsh Frontal-Delaunay), `file`")
    Lx: float = doc(200.0, "rectangle length (downhill)")
    Ly: float = doc(10.0, "rectangle width (across)")
    dx: float = doc(0.5, "element size; for `unstructured`, the gmsh size")
    dy: float = doc(0.0, "rectangle y spacing (0 means `dx`)")
    left: str = doc("periodic", "rectangle side x = 0: `periodic` (in pairs), `wall`, `inflow`, `outflow`")
    right: str = doc("periodic", "side x = Lx (as `left`)")
    bottom: str = doc("periodic", "side y = 0 (as `left`)")
    top: str = doc("periodic", "side y = Ly (as `left`)")
    file: str = doc("", "`kind = \"file\"`: any mesh meshio reads, relative to the config; gmsh physical"
                        " names `wall`, `inflow`, `outflow` tag the boundary")
    periodic: str = doc("", "`kind = \"file\"`: directions (`\"x\"`, `\"y\"`, `\"xy\"`) in which the"
                            " bounding-box sides are identified (nodes matched geometrically)")
    refine: int = doc(0, "uniform refinements of the mesh made or read (each triangle into four): a nested"
                         " family at h, h/2, h/4 for a space-convergence study; fixed meshes only")

    def check_file(self):
        """A mesh file that is named must exist (checked where a config is read, not when one is made)."""
        if self.kind == "file":
            _require(os.path.isfile(self.file), "mesh.file", f"not found: {self.file}")

    def check(self):
        _require(self.kind in MESH_KINDS, "mesh.kind", f"must be one of {MESH_KINDS}, got {self.kind!r}")
        _require(0 <= self.refine <= MAX_REFINE, "mesh.refine", f"must be in [0, {MAX_REFINE}], got {self.refine}")
        if self.kind == "file":
            _require(self.file, "mesh.file", "must name a mesh file when mesh.kind = 'file'")
            return
        for k in ("Lx", "Ly", "dx"):
            _require(getattr(self, k) > 0, f"mesh.{k}", f"must be > 0, got {getattr(self, k)}")
        _require(self.dy >= 0, "mesh.dy", f"must be >= 0 (0 means dx), got {self.dy}")
        for side in ("left", "right", "bottom", "top"):
            value = getattr(self, side)
            _require(value in SIDE_VALUES, f"mesh.{side}", f"must be one of {SIDE_VALUES}, got {value!r}")


@dataclass(frozen=True)
class Parameters(_Section):
    """Model parameters. Defaults: the paper's Fig. 3 (delta0 = 1.16, alpha = 0.14, |beta| = 2).

    phi = tan(chute angle) is not given by the paper; 0.5 (about 26.6 degrees) is our default.
    beta is signed and used as printed, delta = delta0 + beta h_x (docs/paper.md, the sign of beta).
    """

    section = "parameters"
    alpha: float = doc(0.14, "transport coefficient (> 0)")
    phi: float = doc(0.5, "tan of the chute angle (> 0); the paper gives no value (docs/paper.md)")
    delta0: float = doc(1.16, "control parameter")
    beta: float = doc(-2.0, "slope correction, used exactly as printed: delta = delta0 + beta h_x"
                            " (sign: docs/paper.md)")

    def check(self):
        _require(0 < self.alpha <= 1e3, "parameters.alpha", f"must be in (0, 1000], got {self.alpha}")
        _require(self.phi > 0, "parameters.phi", f"must be > 0 (it is tan of the chute angle), got {self.phi}")


@dataclass(frozen=True)
class FieldSettings(_Section):
    section = "fields"
    phi: str = doc("", "a varying inclination: numpy expression of x, y replacing `parameters.phi` (docs/chutes.md)")
    delta0: str = doc("", "likewise for `parameters.delta0`")

    def check(self):
        for f in fields(self):
            text = getattr(self, f.name)
            if text:
                try:
                    compile_expression(text, f"fields.{f.name}")
                except FieldError as exc:
                    raise ConfigError(str(exc)) from None

    def expressions(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Initial(_Section):
    """A flat deposit h0 with a stripe of extra height dh along y, fluidized:

        s(x) = (tanh((x - xc + w/2) / e) - tanh((x - xc - w/2) / e)) / 2     (smoothed box)
        h    = (h0 + dh s(x)) (1 + noise xi_h),    A = A0 s(x) (1 + noise xi_A)

    with xi uniform in [-1, 1], drawn from ``seed``: per dof (``noise_length`` = 0), or at the
    nodes of a square lattice of spacing about ``noise_length`` over the bounding box (periodic
    where the domain is) and interpolated bilinearly to the dofs. Per-dof noise is a different
    field on every mesh, with a power per Fourier mode that falls with the mesh size; lattice
    noise is the same field on every mesh finer than its spacing, as a resolution study needs.
    On a periodic x-axis the box is wrapped (the distance to the stripe centre is taken modulo Lx).
    """

    section = "initial"
    h0: float = doc(H0, "deposit thickness")
    dh: float = doc(2.0, "extra height of the stripe")
    width: float = doc(20.0, "stripe width w")
    x_center: float = doc(20.0, "stripe centre (from the mesh's left end)")
    A0: float = doc(1.0, "A in the stripe (0 outside)")
    edge: float = doc(1.0, "width of the stripe's tanh edges")
    noise: float = doc(0.0, "relative noise on h and A (uniform in [-1, 1] at every dof, or at the lattice nodes)")
    seed: int = doc(0, "seed of the noise")
    noise_length: float = doc(0.0, "0: the noise is drawn at every dof (so it depends on the mesh); > 0: on a"
                                   " lattice of this spacing, interpolated to the dofs (the same on every mesh)")

    def check(self):
        _require(0 < self.h0 <= MAX_THICKNESS, "initial.h0",
                 f"must be in (0, {MAX_THICKNESS:g}] (layer thickness, in grains), got {self.h0}")
        _require(0 < self.h0 + self.dh <= MAX_THICKNESS, "initial.dh",
                 f"= {self.dh} makes the stripe thickness h0 + dh outside (0, {MAX_THICKNESS:g}] grains")
        for name in ("width", "edge"):
            _require(getattr(self, name) > 0, f"initial.{name}", f"must be > 0, got {getattr(self, name)}")
        _require(self.A0 >= 0, "initial.A0", f"must be >= 0, got {self.A0}")
        _require(0 <= self.noise < 1, "initial.noise", f"must be in [0, 1), got {self.noise}")
        _require(0 <= self.seed < 2**63, "initial.seed", f"must be in [0, 2^63), got {self.seed}")
        _require(self.noise_length >= 0, "initial.noise_length", f"must be >= 0, got {self.noise_length}")

    def stripe(self, x: np.ndarray, Lx: float | None) -> np.ndarray:
        d = x - self.x_center
        if Lx is not None:
            d = (d + 0.5 * Lx) % Lx - 0.5 * Lx
        return 0.5 * (np.tanh((d + 0.5 * self.width) / self.edge) - np.tanh((d - 0.5 * self.width) / self.edge))

    def __call__(self, domain) -> np.ndarray:
        """u0 = (h, A) on the dofs of a ``mesh.Domain``."""
        x = domain.dof_coords[0]
        x0, x1, _, _ = domain.bbox
        s = self.stripe(x - x0, (x1 - x0) if "x" in domain.periodic else None)
        rng = np.random.default_rng(self.seed)
        if self.noise_length > 0:
            xi = self._lattice_noise(domain, rng)
        elif getattr(domain, "part", None) is not None:  # a distributed mesh: drawn in the whole's numbering
            xi = rng.uniform(-1.0, 1.0, size=(2, domain.part.total))[:, domain.part.natural]
        else:
            xi = rng.uniform(-1.0, 1.0, size=(2, len(x)))
        h = (self.h0 + self.dh * s) * (1.0 + self.noise * xi[0])
        A = self.A0 * s * (1.0 + self.noise * xi[1])
        return np.concatenate([h, A])

    def _lattice_noise(self, domain, rng) -> np.ndarray:
        """xi_h, xi_A (2, ndof): uniform values at the lattice nodes, bilinear in between."""
        x0, x1, y0, y1 = domain.bbox
        n, w = [], []
        for k, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
            cells = max(1, int(round((hi - lo) / self.noise_length)))
            n.append(cells if "xy"[k] in domain.periodic else cells + 1)  # a periodic lattice wraps
            w.append((cells, lo, (hi - lo) / cells))
        _require(n[0] * n[1] <= 10**8, "initial.noise_length", f"= {self.noise_length:g} makes a noise lattice"
                 f" of {n[0]} x {n[1]} nodes (at most 1e8)")
        xi = rng.uniform(-1.0, 1.0, size=(2, n[1], n[0]))
        idx, frac = [], []
        for k, (cells, lo, step) in enumerate(w):
            u = np.clip((domain.dof_coords[k] - lo) / step, 0.0, cells)
            i = np.minimum(np.floor(u).astype(int), cells - 1)
            idx.append((i, (i + 1) % n[k]))
            frac.append(u - i)
        (i0, i1), (j0, j1) = idx
        fx, fy = frac
        return ((1 - fy) * ((1 - fx) * xi[:, j0, i0] + fx * xi[:, j0, i1])
                + fy * ((1 - fx) * xi[:, j1, i0] + fx * xi[:, j1, i1]))


@dataclass(frozen=True)
class BoundarySettings(_Section):
    section = "boundary"
    h_in: float = doc(0.0, "thickness held at `inflow` (0 means `initial.h0`); A = 0 is held there too")

    def check(self):
        _require(self.h_in >= 0, "boundary.h_in", f"must be >= 0 (0 means initial.h0), got {self.h_in}")


@dataclass(frozen=True)
class TimeOptions(_Section):
    section = "time"
    t_end: float = doc(100.0, "end time")
    dt_init: float = doc(1e-2, "first step")
    dt_min: float = doc(1e-7, "smallest step: below it the run stops (exit 1, restartable)")
    dt_max: float = doc(5.0, "largest step")
    rtol: float = doc(1e-3, "relative local error tolerance (weighted max norm)")
    atol: float = doc(1e-3, "absolute local error tolerance")
    adaptive: bool = doc(True, "false: fixed steps of `dt_init` (for time-convergence studies)")
    max_growth: float = doc(2.0, "largest step ratio (BDF2 needs < 1 + sqrt 2)")

    @classmethod
    def fixed(cls, dt: float, t_end: float) -> "TimeOptions":
        """Equal steps dt to t_end, no error control (convergence studies, growth rates)."""
        return cls(t_end=t_end, dt_init=dt, dt_max=dt, adaptive=False)

    def check(self):
        _require(self.t_end > 0, "time.t_end", f"must be > 0, got {self.t_end}")
        for k in ("dt_init", "dt_min", "dt_max", "rtol", "atol"):
            _require(getattr(self, k) > 0, f"time.{k}", f"must be > 0, got {getattr(self, k)}")
        _require(self.dt_min <= self.dt_init <= self.dt_max, "time.dt_init",
                 f"must lie in [dt_min, dt_max] = [{self.dt_min}, {self.dt_max}], got {self.dt_init}")
        _require(1.0 < self.max_growth < 1.0 + math.sqrt(2.0), "time.max_growth",
                 f"must be in (1, 1 + sqrt 2) for BDF2 stability, got {self.max_growth}")
        _require(self.t_end / self.dt_max <= MAX_STEPS, "time.t_end", f"= {self.t_end:g} takes at least"
                 f" {self.t_end / self.dt_max:.3g} steps of time.dt_max = {self.dt_max:g}; at most {MAX_STEPS:.0e}")


@dataclass(frozen=True)
class SolverOptions(_Section):
    section = "solver"
    linear: str = doc("auto", "`direct` (SuperLU), `amg` (GMRES + Ruge-Stüben AMG), `auto`: direct up to"
                              " `direct_max_dofs` unknowns")
    direct_max_dofs: int = doc(5000, "largest system (unknowns) `auto` solves directly (GMRES + AMG is faster above)")
    krylov_rtol: float = doc(1e-9, "the tightest GMRES tolerance on the true relative residual")
    krylov_forcing: float = doc(1e-2, "the loosest: Newton iteration k solves to max(krylov_rtol, min(this,"
                                      " 0.9 (|R_k| / |R_k-1|)^2)) (Eisenstat-Walker); = krylov_rtol: fixed")
    krylov_maxiter: int = doc(400, "GMRES iteration limit")
    newton_tol: float = doc(0.1, "Newton stops when the weighted update (in units of the local error"
                                 " tolerance) is below this, or what is left is predicted to be (CVODE: 0.1)")
    newton_max_iter: int = doc(12, "Newton iteration limit (then the step is retried smaller)")
    clip_negative_A: bool = doc(True, "set A = max(A, 0) after each step (the amount is logged as"
                                      " `A_min_raw`)")
    amg_reuse_steps: int = doc(10, "steps for which the J_AA preconditioner is kept")
    backend: str = doc("auto", "linear algebra: `scipy` (one process), `petsc` (petsc4py, one or many MPI ranks),"
                               " `auto`: petsc under mpirun, else scipy (docs/parallel.md)")
    petsc_options: str = doc("", "PETSc options for the petsc backend, as on PETSc's command line (`-ksp_type bcgs"
                                 " -fieldsplit_h_pc_hypre_boomeramg_strong_threshold 0.5`), checked before the run")

    def check(self):
        _require(self.linear in ("auto", "direct", "amg"), "solver.linear",
                 f"must be auto, direct or amg, got {self.linear!r}")
        _require(self.backend in ("auto", "scipy", "petsc"), "solver.backend",
                 f"must be auto, scipy or petsc, got {self.backend!r}")
        for k in ("krylov_rtol", "newton_tol"):
            _require(getattr(self, k) > 0, f"solver.{k}", f"must be > 0, got {getattr(self, k)}")
        _require(self.krylov_rtol <= self.krylov_forcing < 1, "solver.krylov_forcing",
                 f"must lie in [krylov_rtol, 1), got {self.krylov_forcing}")
        for k in ("krylov_maxiter", "newton_max_iter", "direct_max_dofs", "amg_reuse_steps"):
            _require(getattr(self, k) >= 1, f"solver.{k}", f"must be >= 1, got {getattr(self, k)}")


@dataclass(frozen=True)
class OutputSettings(_Section):
    section = "output"
    interval: float = doc(10.0, "time between VTU outputs and checkpoints")

    def check(self):
        _require(self.interval > 0, "output.interval", f"must be > 0, got {self.interval}")


@dataclass(frozen=True)
class AnalysisSettings(_Section):
    section = "analysis"
    front_field: str = doc("A", "the leading edge x0(y) is where `A` (or `h` - h0) falls below the threshold")
    front_threshold: float = doc(0.1, "that threshold (> 0)")
    lines: int = doc(0, "sampling lines across the slope (0: automatic, the node rows of a structured mesh)")

    def check(self):
        _require(self.front_field in ("A", "h"), "analysis.front_field",
                 f"must be 'A' or 'h', got {self.front_field!r}")
        _require(self.front_threshold > 0, "analysis.front_threshold", f"must be > 0, got {self.front_threshold}")
        _require(0 <= self.lines <= MAX_LINES, "analysis.lines",
                 f"must be in [0, {MAX_LINES}] (0: automatic), got {self.lines}")


@dataclass(frozen=True)
class AdaptSettings(_Section):
    """Adaptive meshes (adapt.py): the base mesh refined toward dx_min near the front, rebuilt as
    the avalanche moves. The base is the ``[mesh]`` rectangle at ``dx_max`` (or the file's mesh)."""

    section = "adapt"
    enabled: bool = doc(False, "follow the avalanche with an adaptive mesh")
    dx_min: float = doc(0.5, "finest element size, at the front (rounded down to a base cell / 2^k, the size the"
                             " mesh has)")
    dx_max: float = doc(4.0, "coarsest size (static deposit, far behind); the base mesh of `rectangle` and"
                             " `unstructured` kinds (`mesh.dx` is then unused); a file's mesh is its own base")
    grad_h: float = doc(0.05, "refine where the slope of h (norm of grad h) exceeds this and A > 1e-3 (a static"
                              " deposit is never marked; 0: off)")
    grad_A: float = doc(0.02, "refine where the norm of grad A exceeds this and A > 1e-3 (0: off)")
    A_above: float = doc(0.0, "refine where A > this (0: off)")
    body_dx: float = doc(0.0, "a second, coarser fine zone: cells of this size (rounded down as dx_min) where"
                              " the body criteria mark, the fine zone of dx_min kept for what grad_h, grad_A"
                              " and A_above mark (0: off, one zone)")
    body_grad_h: float = doc(0.05, "the body zone's criterion on the slope of h, as grad_h (0: off)")
    body_grad_A: float = doc(0.02, "the body zone's criterion on grad A, as grad_A (0: off)")
    buffer: float = doc(8.0, "the fine zone reaches this far (grains) beyond the marked elements")
    grading: float = doc(0.5, "beyond the buffer the size grows by this per unit distance (bounded grading)")
    interval: int = doc(0, "steps between adaptations; 0: automatic, when the marked region has moved"
                           " `trigger` x buffer from where the mesh was made for it")
    trigger: float = doc(0.5, "fraction of the buffer used up that triggers an automatic adaptation")
    transfer_tol: float = doc(1.0, "largest change of h or A at an old node that a new mesh may make, in the"
                                   " step error's units (du / (atol + rtol u), in size); where coarsening would"
                                   " change more, the old size is kept from then on (0: off)")
    max_nodes: int = doc(2_000_000, "largest adaptive mesh; beyond it the run stops (exit 1, restartable)")

    def check(self):
        for k in ("dx_min", "dx_max", "buffer", "grading"):
            _require(getattr(self, k) > 0, f"adapt.{k}", f"must be > 0, got {getattr(self, k)}")
        _require(self.dx_min <= self.dx_max, "adapt.dx_min", f"must be <= adapt.dx_max = {self.dx_max}, got"
                 f" {self.dx_min}")
        _require(self.dx_max / self.dx_min <= 2.0**12, "adapt.dx_min", f"gives more than 12 levels below dx_max"
                 f" = {self.dx_max}, got {self.dx_min}")
        for k in ("grad_h", "grad_A", "A_above", "transfer_tol", "body_dx", "body_grad_h", "body_grad_A"):
            _require(getattr(self, k) >= 0, f"adapt.{k}", f"must be >= 0 (0: off), got {getattr(self, k)}")
        if self.body_dx:
            _require(self.dx_min < self.body_dx <= self.dx_max, "adapt.body_dx",
                     f"must be in (adapt.dx_min, adapt.dx_max] = ({self.dx_min}, {self.dx_max}], got {self.body_dx}")
            _require(self.body_grad_h > 0 or self.body_grad_A > 0, "adapt.body_grad_h",
                     "with body_grad_A both 0 the body zone marks nothing: set one, or adapt.body_dx = 0")
        if self.enabled:
            _require(self.grad_h > 0 or self.grad_A > 0 or self.A_above > 0, "adapt.grad_h",
                     "with grad_A and A_above all 0 marks nothing: set at least one criterion")
        _require(self.interval >= 0, "adapt.interval", f"must be >= 0 (0: automatic), got {self.interval}")
        _require(0 < self.trigger <= 1, "adapt.trigger", f"must be in (0, 1], got {self.trigger}")
        _require(1000 <= self.max_nodes <= MAX_ADAPT_NODES, "adapt.max_nodes",
                 f"must be in [1000, {MAX_ADAPT_NODES}], got {self.max_nodes}")


@dataclass(frozen=True)
class SchemeSettings(_Section):
    section = "scheme"
    mass_h: str = doc("consistent", "mass matrix of the h-equation: `consistent` (exact int phi_i phi_j, on the"
                                    " stiffness pattern) or `lumped` (the vertex rule); either keeps the mass exact")
    mass_A: str = doc("consistent", "mass matrix of the A-equation: `consistent` or `lumped` (with the nodal"
                                    " reaction an M-matrix, so A >= 0 without clipping)")
    reaction: str = doc("gauss", "quadrature of the reaction int f(A, h, h_x) v: `gauss` (the Gauss rule of"
                                 " `gauss_degree` per element) or `nodal` (the vertex rule: f at the nodes, with"
                                 " the nodal h_x)")
    mobility: str = doc("gauss", "quadrature of the mobility h^3 A+ in the flux of h: `gauss` (the Gauss rule of"
                                 " `gauss_degree`) or `centroid` (one point per element)")
    gauss_degree: int = doc(2, "degree of the `gauss` rules: 2, 4 or 6 (triangles: 3, 6 or 12 points; the line"
                               " tools: Gauss-Legendre of 2, 3 or 4 points)")

    FRONT_DX = 0.5  # the largest front cell the default rules were checked stable at (1: not)

    @property
    def uses_gauss(self) -> bool:  # whether a term takes the Gauss rule, so that gauss_degree matters
        return "gauss" in (self.reaction, self.mobility)

    def warn_if_coarse(self, dx: float) -> None:
        """Warn (event "scheme") if front cells of dx > FRONT_DX may grow a spurious mode (docs/accuracy.md)."""
        if self.mass_h == "consistent" and self.mobility == "gauss" and dx > self.FRONT_DX * (1 + 1e-6):
            warn("scheme", f"cells of {dx:.3g} at the front: the consistent h-mass with the Gauss mobility is checked"
                 f" on cells of {self.FRONT_DX:g} and finer (on cells of 1 a transverse mode grows that decays on finer"
                 ' meshes, docs/accuracy.md); refine the front, or set scheme.mass_h = "lumped"', front_dx=dx)

    def describe(self) -> str:
        """One line for a run's log: the mass matrices and the quadrature rules."""
        rule = f"the {GAUSS_DEGREES[self.gauss_degree]}-point Gauss rule (degree {self.gauss_degree})"
        masses = f"{self.mass_h} masses" if self.mass_h == self.mass_A else f"{self.mass_h} h-, {self.mass_A} A-mass"
        if self.reaction == self.mobility == "gauss":
            return f"{masses}; the reaction and the mobility by {rule}"
        return (f"{masses}; the reaction {'by ' + rule if self.reaction == 'gauss' else 'at the vertices'}, the"
                f" mobility {'by ' + rule if self.mobility == 'gauss' else 'at the centroid'}")

    @classmethod
    def lumped(cls) -> "SchemeSettings":
        """The lumped scheme (lumped masses, nodal reaction, centroid mobility; an M-matrix A-equation)."""
        return cls(mass_h="lumped", mass_A="lumped", reaction="nodal", mobility="centroid")

    def check(self):
        for k, allowed in (("mass_h", MASS_MATRICES), ("mass_A", MASS_MATRICES), ("reaction", REACTION_RULES),
                           ("mobility", MOBILITY_RULES), ("gauss_degree", tuple(GAUSS_DEGREES))):
            _require(getattr(self, k) in allowed, f"scheme.{k}", f"must be one of {allowed}, got {getattr(self, k)!r}")


SECTIONS = {cls.section: cls for cls in (MeshSettings, Parameters, FieldSettings, Initial, BoundarySettings,
                                          TimeOptions, SolverOptions, SchemeSettings, OutputSettings,
                                          AnalysisSettings, AdaptSettings)}


def _documented(cls) -> None:
    """Give a section's dataclass its numpydoc: its own summary (or the section's name) and a
    Parameters entry per field, from the field's line of the configuration reference."""
    own = cls.__doc__ if cls.__doc__ and not cls.__doc__.startswith(f"{cls.__name__}(") else (
        f"The ``[{cls.section}]`` section of a config, its values checked when it is made.")
    indent = "    " if "\n" in own else ""
    lines = [own.rstrip(), "", f"{indent}Parameters", f"{indent}----------"]
    for f in fields(cls):
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        lines += [f"{indent}{f.name} : {kind}, default {f.default!r}", f"{indent}    {f.metadata['doc']}"]
    cls.__doc__ = "\n".join(lines) + "\n"


for _cls in SECTIONS.values():
    _documented(_cls)
# the defaults, derived from the dataclasses
SCHEMA = {name: {f.name: f.default for f in fields(cls)} for name, cls in SECTIONS.items()}
assert all(f.default is not MISSING for cls in SECTIONS.values() for f in fields(cls))
