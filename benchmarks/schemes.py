"""The planar front's speed for each choice of [scheme]: the accuracy a node buys.

    python benchmarks/schemes.py --out DIR [--dx-min 1,0.5,0.25,0.125] [--t-end 150] [--only NAME,...]
    python benchmarks/schemes.py --from DIR [--reference 3.048]        # the table, in markdown
    python benchmarks/schemes.py --cost 60000 [--repeat 3]              # one step's cost per variant
    python benchmarks/schemes.py --state RUN_DIR [--steps 30] [--renumber]  # steps from a run's checkpoint
    python benchmarks/schemes.py --growth 0.06,0.08 [--dx 0.5] [--dt 0.025]  # 2D growth rates against lambda(q)
    python benchmarks/schemes.py --line 0.06,0.07,0.08 [--only ...]    # the line tools' V and lambda(q); p2: V
    python benchmarks/schemes.py --pattern                              # non-zeros per unknown, P1 and P2
    ... --gauss-degree 4                                                # every variant with scheme.gauss_degree = 4

Each variant is ``benchmarks/planar_front.py`` (the Fig. 3 stripe on a periodic strip 2 wide,
adaptive, no noise) with its [scheme] settings, into DIR/NAME. The table gives, per variant and
dx_min: mean nodes, steps, mean dt, wall time, V over t = 100-150, its error against
``--reference`` (default 3.048, the extrapolation of the lumped scheme's five sizes down to
0.0625, docs/adaptive.md), the observed order, h_max at t = 150, and the smallest A before clipping.

``--growth Q``: the 2D growth rate of a transverse mode of the soliton of docs/stability.md (alpha
0.08, delta0 1.15, m = 102) on the walled half-strip (``study.growth.measure``, fixed steps
``--dt``, to t = 20, moving window) at ``--dx``, for the lumped and the default scheme, against
the converged lambda(q) of the line problem (extrapolated from dx = 0.0625 and 0.03125). Several
``--dt`` halvings also give the rate extrapolated to dt -> 0.

``--line Q``: the soliton tool's V, h_max and lambda(q) at the wavenumbers Q for the same soliton
(m = 102) on uniform lines dx = 1, 0.5, 0.25, 0.125, per variant, with the translation eigenvalue
lambda(0) (zero for the exact soliton), and V's error against the extrapolation of the finest three.

``--cost N``: one backward-Euler step (dt = 0.1, Newton to the default tolerance) on the
fluidized periodic square of ``benchmarks/step.py`` with about N nodes, for every variant,
alternated ``--repeat`` times in one process; the best time of each, and its ratio to lumped.
"""
import argparse
import contextlib
import io
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import planar_front  # noqa: E402  (benchmarks/planar_front.py)

import fem_avalanche as fa  # noqa: E402
from fem_avalanche.runner.output import read_diagnostics  # noqa: E402

LUMPED = {"mass_h": "lumped", "mass_A": "lumped", "reaction": "nodal", "mobility": "centroid",
          "gauss_degree": fa.SchemeSettings().gauss_degree}
VARIANTS = {name: dict(LUMPED, **kw) for name, kw in {  # name -> [scheme], every key given
    "lumped": {},
    "consistent": {"mass_h": "consistent", "mass_A": "consistent"},
    "consistent_h": {"mass_h": "consistent"},
    "consistent_A": {"mass_A": "consistent"},
    "gauss_reaction": {"reaction": "gauss"},
    "gauss_reaction_consistent": {"reaction": "gauss", "mass_h": "consistent", "mass_A": "consistent"},
    "gauss_all_consistent": {"reaction": "gauss", "mobility": "gauss", "mass_h": "consistent",
                             "mass_A": "consistent"},
    "gauss_all": {"reaction": "gauss", "mobility": "gauss"},
    "gauss_all_consistent_h": {"reaction": "gauss", "mobility": "gauss", "mass_h": "consistent"},
    "gauss_all_consistent_A": {"reaction": "gauss", "mobility": "gauss", "mass_A": "consistent"},
    "gauss_reaction_consistent_A": {"reaction": "gauss", "mass_A": "consistent"},
}.items()}


# the lumped scheme's extrapolations from five sizes down to 0.0625 (docs/adaptive.md)
REFERENCE = {"V_50_100": 2.681, "V_100_150": 3.048, "V_150_300": 3.361, "h_max_150": 6.280}


def with_degree(degree: int) -> None:
    """Every variant's Gauss rules (``scheme.gauss_degree``) of this degree, in this process."""
    for kw in VARIANTS.values():
        kw["gauss_degree"] = degree


def expanded(only, degrees=None) -> dict:
    """{label: [scheme] settings} of the variants ``only``, each Gauss variant once per degree in
    ``degrees`` (None: its own), labelled "NAME, degree D" where there are several."""
    out = {}
    for name in only:
        kw = VARIANTS[name]
        gauss = fa.SchemeSettings(**kw).uses_gauss
        for d in degrees if gauss and degrees else (kw["gauss_degree"],):
            out[name + (f", degree {d}" if gauss and degrees and len(degrees) > 1 else "")] = dict(kw, gauss_degree=d)
    return out


def table(root: str, reference: float) -> str:
    ref = dict(REFERENCE, V_100_150=reference)
    keys = ("V_50_100", "V_100_150", "V_150_300", "h_max_150")
    lines = ["| scheme | dx_min | nodes | steps | mean dt | wall | V(50-100) | V(100-150) | V(150-300) | h_max(150)"
             " | order of V(100-150) | min A |", "|---" * 12 + "|"]
    for name in VARIANTS:
        if not os.path.isdir(os.path.join(root, name)):
            continue
        dirs = sorted((os.path.join(root, name, d) for d in os.listdir(os.path.join(root, name)) if d.startswith("dx")),
                      key=lambda p: -float(os.path.basename(p)[2:]))
        rows = [planar_front.summarize(d) for d in dirs]
        planar_front.richardson(rows, "V_100_150")
        for d, r in zip(dirs, rows):
            a_min = float(np.min(read_diagnostics(os.path.join(d, "diagnostics.csv"))["A_min_raw"]))
            order = "" if math.isnan(r["order"]) else f"{r['order']:.2f}"
            cells = " | ".join("" if math.isnan(r[k]) else f"{r[k]:.4f} ({r[k] / ref[k] - 1:+.2%})" for k in keys)
            lines.append(f"| {name} | {r['dx_min']:g} | {r['nodes_mean']} | {r['steps']} | {r['dt_mean']:.4f} |"
                         f" {r['wall_min'] * 60:.0f} s | {cells} | {order} | {a_min:.1e} |")
    return "\n".join(lines)


def cost(nodes: int, repeat: int, only=None, degrees=None) -> str:
    import step  # benchmarks/step.py: the fluidized square

    variants = expanded(only or list(VARIANTS), degrees)
    best = {name: float("inf") for name in variants}
    newton = {}
    dom, params, base_stepper, u0 = step.fluidized(nodes)
    steppers = {}
    for name, kw in variants.items():
        scheme = fa.SchemeSettings(**kw)
        steppers[name] = fa.solver.BDF2(fa.solver.P1System(dom, params, scheme), base_stepper.time, base_stepper.solver)
    for _ in range(repeat):
        for name, st in steppers.items():
            st.linear.reset()
            state = st.initial_state(u0)
            t = time.perf_counter()
            _, rep = st.solve_step(state, 0.1)
            best[name] = min(best[name], time.perf_counter() - t)
            newton[name] = (rep.newton, rep.krylov)
    first = next(iter(variants))
    lines = [f"one backward-Euler step, dt = 0.1, {dom.ndof} nodes (best of {repeat}, alternated)",
             f"| scheme | seconds | / {first} | Newton | Krylov |", "|---|---|---|---|---|"]
    for name in variants:
        lines.append(f"| {name} | {best[name]:.3f} | {best[name] / best[first]:.2f} | {newton[name][0]} |"
                     f" {newton[name][1]} |")
    return "\n".join(lines)


def deposit_cost(nodes: int, repeat: int, only, degrees=None) -> str:
    """Steps of the Fig. 3 stripe on a mostly static deposit (a 4:1 periodic rectangle, dx = 0.5,
    the stripe at x = 40): seconds per step after five steps, over 40, per variant, alternated."""
    ny = int(np.sqrt(nodes / 4.0) / 2.0)  # 2 ny cells across, 8 ny along: about 16 ny^2 nodes
    best, krylov, variants = {}, {}, expanded(only, degrees)
    for _ in range(repeat):
        for name, kw in variants.items():
            cfg = fa.Config().updated(mesh=dict(Lx=4.0 * ny, Ly=float(ny), dx=0.5), initial=dict(x_center=40.0,
                                      noise=0.01), solver=dict(linear="amg"), scheme=kw)
            sim = fa.Simulation(cfg)
            state = sim.stepper.initial_state(sim.u0)
            for _ in range(5):
                state, _ = sim.stepper.step(state, state.dt_next)
            t, its = time.perf_counter(), 0
            for _ in range(40):
                state, rep = sim.stepper.step(state, state.dt_next)
                its += rep.krylov_iterations
            best[name] = min(best.get(name, np.inf), (time.perf_counter() - t) / 40)
            krylov[name] = its / 40
    first = next(iter(variants))
    lines = [f"a stripe on a static deposit, {sim.system.n} nodes, 40 steps (best of {repeat}, alternated)",
             f"| scheme | ms / step | / {first} | Krylov / step |", "|---|---|---|---|"]
    lines += [f"| {n} | {1e3 * best[n]:.0f} | {best[n] / best[first]:.2f} | {krylov[n]:.1f} |" for n in variants]
    return "\n".join(lines)


def renumbered_start(sim, start):
    """The checkpoint's mesh in the order adapted meshes get (``meshtri.renumbered``), with its
    state, fields and inflow values moved to the new dof numbers: (domain, state, fields, inflow)."""
    import copy

    from fem_avalanche.meshing.meshtri import renumbered

    old = sim.domain
    p, t, node = renumbered(old.mesh)  # node: new node -> old node
    new = sim.adapter.domain_of(p, t)
    dof = np.empty(new.ndof, np.int64)  # new dof -> old dof
    dof[new.dof] = old.dof[node]
    n = old.ndof

    def moved(u):
        return np.concatenate([u[:n][dof], u[n:][dof]]) if np.ndim(u) and len(u) == 2 * n else u

    state = copy.deepcopy(start)
    state.states = [moved(u) for u in start.states]
    fields = {k: v[dof] for k, v in sim.fields.items()} if sim.fields else sim.fields
    return new, state, fields, moved(sim.inflow_values)


def state_cost(run_dir: str, steps: int, repeat: int, only, renumber: bool = False, degrees=None) -> str:
    """Steps from a run's own checkpoint (its mesh, state and dt) with each variant's rules,
    ``steps`` of them, alternated ``repeat`` times in one process: ms a step (best), Newton and
    Krylov iterations, and which preconditioner J_AA got. ``renumber``: also on the checkpoint's
    mesh renumbered as adapted meshes are now (a checkpoint written before keeps the old order).
    ``degrees``: the Gauss variants with the Gauss rules of each degree (None: the variant's)."""
    import copy

    from fem_avalanche.config import loader as config
    from fem_avalanche.runner.simulation import Simulation
    from fem_avalanche.solver.assembly import P1System
    from fem_avalanche.solver.timestep import BDF2

    cfg = config.load(os.path.join(run_dir, "config.toml"))
    sim = Simulation(cfg)
    start = sim.restore(run_dir).state
    cases = {"": (sim.domain, start, sim.fields, sim.inflow_values)}
    if renumber:
        cases[", renumbered"] = renumbered_start(sim, start)
    steppers, starts = {}, {}
    for name, kw in expanded(only, degrees).items():
        scheme = fa.SchemeSettings(**kw)
        for label, (domain, state, fields, inflow) in cases.items():
            key = name + label
            S = P1System(domain, sim.params, scheme, fields=fields)
            steppers[key] = BDF2(S, cfg.time, cfg.solver, u_dirichlet=inflow)
            starts[key] = state
    best, counts = {}, {}
    for _ in range(repeat):
        for name, B in steppers.items():
            state, newton, krylov = copy.deepcopy(starts[name]), 0, 0
            B.linear.reset()
            t = time.perf_counter()
            for _ in range(steps):
                state, rep = B.step(state, state.dt_next)
                newton, krylov = newton + rep.newton_iterations, krylov + rep.krylov_iterations
            best[name] = min(best.get(name, np.inf), (time.perf_counter() - t) / steps)
            counts[name] = (newton / steps, krylov / steps, type(B.linear.A_preconditioner).__name__)
    only, first = list(steppers), next(iter(steppers))
    lines = [f"{steps} steps from {run_dir} at t = {start.t:g}, {sim.system.n} nodes (best of {repeat}, alternated)",
             f"| scheme | ms / step | / {first} | Newton, Krylov / step | J_AA's preconditioner |",
             "|---|---|---|---|---|"]
    lines += [f"| {n} | {1e3 * best[n]:.0f} | {best[n] / best[first]:.2f} | {counts[n][0]:.2f}, {counts[n][1]:.1f} |"
              f" {counts[n][2]} |" for n in only]
    return "\n".join(lines)


def line_reference(params, qs, dxs=(0.0625, 0.03125)):
    """lambda(q) of the converged line problem: the lumped line at the two finest ``dxs``,
    extrapolated at order 2 (observed: 1.9-2.0 from dx = 0.125 on)."""
    from fem_avalanche.onedim import soliton, stability

    line = fa.SchemeSettings.lumped()
    lam = [stability.TransverseStability(soliton.reach(params, m=102.0, dx=dx, x_min=-200.0, scheme=line))
           for dx in dxs]
    coarse, fine = ([T.leading(q).lam.real for q in qs] for T in lam)
    return [f + (f - c) / 3.0 for c, f in zip(coarse, fine)]


def growth_rates(qs, dx: float, dts, only) -> str:
    from fem_avalanche.onedim import soliton
    from fem_avalanche.study import growth

    params = fa.Parameters(alpha=0.08, delta0=1.15)
    # the start as in every earlier table; the rate is the 2D solver's
    sol = soliton.reach(params, m=102.0, dx=0.25, x_min=-200.0, scheme=fa.SchemeSettings.lumped())
    refs = dict(zip(qs, line_reference(params, qs)))
    lines = [f"2D growth rate against lambda(q) (the line extrapolated from dx = 0.0625, 0.03125), walled "
             f"half-strip, dx = {dx:g}, fixed dt, t = 0-20",
             "| scheme | q | dt | lambda(q) | 2D rate | difference | nodes | Newton iterations a step | seconds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in only:
        for q in qs:
            rates = []
            for dt in dts:
                g = growth.measure(sol, q, dx=dx, x_min=-150.0, x_max=12.0, dt=dt, t_end=20.0, start="mode",
                                   every=0.5, fit_from=0.25, half=True, scheme=fa.SchemeSettings(**VARIANTS[name]))
                rates.append(g.rate)
                lines.append(f"| {name} | {q:g} | {dt:g} | {refs[q]:.6f} | {g.rate:.6f} | {g.rate / refs[q] - 1:+.2%} |"
                             f" {g.nodes} | {g.newton_iterations / g.steps:.2f} | {g.seconds:.1f} |")
            if len(dts) > 1 and dts[-1] == dts[-2] / 2:  # BDF2: the time error falls 4x a halving
                limit = rates[-1] + (rates[-1] - rates[-2]) / 3.0
                lines.append(f"| {name} | {q:g} | -> 0 | {refs[q]:.6f} | {limit:.6f} |"
                             f" {limit / refs[q] - 1:+.2%} | | | |")
    return "\n".join(lines)


def line(qs, only) -> str:
    from fem_avalanche.onedim import soliton, stability, steady

    params = fa.Parameters(alpha=0.08, delta0=1.15)
    dxs = (1.0, 0.5, 0.25, 0.125)
    only = ["lumped"] + [n for n in only if n != "lumped"]  # the V errors are against its extrapolation
    lines = ["soliton m = 102 (alpha 0.08, delta0 1.15), uniform line on [-200, 30]",
             "| scheme | dx | V | V error | h_max | lambda(0) | "
             + " | ".join(f"lambda({q:g})" for q in qs) + " | seconds |",
             "|---" * (6 + len(qs)) + "|"]
    for name in only:
        rows = []
        if name == "p2":  # P2 elements of twice the size: the same unknowns; no lambda(q) (the line's box scheme is P1)
            start = soliton.reach(params, m=102.0, dx=0.25, x_min=-200.0, scheme=fa.SchemeSettings())
            for dx in dxs:
                t = time.perf_counter()
                rows.append((2 * dx, steady.on_p2(start, 2 * dx, mass=102.0), math.nan, [math.nan] * len(qs),
                             time.perf_counter() - t))
        for dx in dxs if name != "p2" else ():
            t = time.perf_counter()
            sol = soliton.reach(params, m=102.0, dx=dx, x_min=-200.0, scheme=fa.SchemeSettings(**VARIANTS[name]))
            T = stability.TransverseStability(sol)
            trans, _, _ = stability.zero_modes(T, sol)
            lam = [T.leading(q).lam.real for q in qs]
            rows.append((dx, sol, trans.lam.real, lam, time.perf_counter() - t))
        a, b, c = (r[1].V for r in rows[1:])
        p = math.log2((a - b) / (b - c)) if (a - b) * (b - c) > 0 else math.nan
        limit = c + (c - b) / (2**p - 1) if p > 0 else math.nan
        if name == "lumped":
            reference = limit  # every other variant's V error is against the lumped extrapolation too
        own, limit = limit, (reference if name != "lumped" else limit)
        for dx, sol, l0, lam, sec in rows:
            lines.append(f"| {name} | {dx:g} | {sol.V:.6f} | {sol.V / limit - 1:+.3%} | {sol.h_max:.4f} | {l0:.1e} | "
                         + " | ".join(f"{v:.5f}" for v in lam) + f" | {sec:.1f} |")
        lines.append(f"| {name} | extrapolated (order {p:.2f}) | {own:.6f} | {own / limit - 1:+.4%} | | | "
                     + " | " * (len(qs) - 1) + " | |")
    return "\n".join(lines)


def pattern() -> str:
    """Non-zeros per unknown of a P1 and a P2 mass matrix with the same unknowns (P1 on the
    triangles refined once) on the structured square of the 2D meshes."""
    from skfem import Basis, BilinearForm, ElementTriP1, ElementTriP2, MeshTri, asm

    mesh = MeshTri.init_tensor(*[np.linspace(0.0, 1.0, 101)] * 2)
    mass = BilinearForm(lambda u, v, w: u * v)
    rows = []
    for name, m, e in (("P1", mesh.refined(), ElementTriP1()), ("P2", mesh, ElementTriP2())):
        K = asm(mass, Basis(m, e))
        rows.append(f"| {name} | {K.shape[0]} | {K.nnz} | {K.nnz / K.shape[0]:.2f} |")
    return "\n".join(["| element | unknowns | non-zeros | per unknown |", "|---|---|---|---|", *rows])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="run every variant into OUT/NAME")
    ap.add_argument("--from", dest="root", help="print the table of the runs in ROOT")
    ap.add_argument("--dx-min", default="1,0.5,0.25,0.125")
    ap.add_argument("--t-end", type=float, default=150.0)
    ap.add_argument("--only", default="", help="comma-separated variant names (default: all)")
    ap.add_argument("--reference", type=float, default=3.048, help="the converged V(100-150)")
    ap.add_argument("--cost", type=int, help="time one step of every variant on about COST nodes")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--deposit", type=int, help="time steps of a stripe on a static deposit of about DEPOSIT nodes")
    ap.add_argument("--state", help="time steps from this run directory's checkpoint, per variant")
    ap.add_argument("--steps", type=int, default=30, help="--state: steps per variant")
    ap.add_argument("--renumber", action="store_true", help="--state: also on the mesh renumbered as adapted ones are")
    ap.add_argument("--gauss-degrees", help="--state, --deposit, --cost: the Gauss variants with each of these"
                                            " comma-separated degrees, alternated")
    ap.add_argument("--growth", help="comma-separated wavenumbers: growth rates against lambda(q)")
    ap.add_argument("--dx", type=float, default=0.5, help="--growth: the 2D mesh size")
    ap.add_argument("--dt", default="0.025", help="--growth: comma-separated fixed steps (halvings: also dt -> 0)")
    ap.add_argument("--line", help="comma-separated wavenumbers: the line tools' V and lambda(q) per variant")
    ap.add_argument("--pattern", action="store_true", help="non-zeros per unknown of P1 and P2 matrices")
    ap.add_argument("--gauss-degree", type=int, default=fa.SchemeSettings().gauss_degree,
                    help="every variant's scheme.gauss_degree (default: the library's)")
    args = ap.parse_args(argv)
    with_degree(args.gauss_degree)
    degrees = [int(d) for d in args.gauss_degrees.split(",")] if args.gauss_degrees else None
    if args.pattern:
        print(pattern())
        return
    if args.line:
        only = args.only.split(",") if args.only else [*VARIANTS, "p2"]
        print(line([float(q) for q in args.line.split(",")], only))
        return
    if args.growth:
        only = args.only.split(",") if args.only else ["lumped", "gauss_all_consistent"]
        print(growth_rates([float(q) for q in args.growth.split(",")], args.dx,
                           [float(dt) for dt in args.dt.split(",")], only))
        return
    if args.state:
        only = args.only.split(",") if args.only else ["lumped", "gauss_all_consistent"]
        print(state_cost(args.state, args.steps, args.repeat, only, args.renumber, degrees))
        return
    if args.deposit:
        only = args.only.split(",") if args.only else ["lumped", "gauss_all_consistent"]
        print(deposit_cost(args.deposit, args.repeat, only, degrees))
        return
    if args.cost:
        print(cost(args.cost, args.repeat, args.only.split(",") if args.only else None, degrees))
        return
    if args.out:
        names = args.only.split(",") if args.only else list(VARIANTS)
        unknown = [n for n in names if n not in VARIANTS]
        if unknown:
            ap.error(f"--only: unknown variant {unknown[0]!r}; known: {', '.join(VARIANTS)}")
        for name in names:
            sets = [a for k, v in VARIANTS[name].items() for a in ("--set", f"scheme.{k}={v}")]
            with contextlib.redirect_stdout(io.StringIO()):  # each variant's own table: the one below has it
                planar_front.main(["--dx-min", args.dx_min, "--t-end", str(args.t_end), "--out",
                                   os.path.join(args.out, name), *sets])
        args.root = args.out
    if not args.root:
        ap.error("give --out (run) or --from (summarize)")
    print(table(args.root, args.reference))


if __name__ == "__main__":
    main()
