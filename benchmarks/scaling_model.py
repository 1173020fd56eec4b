"""Scaling on paper: a distributed run's predicted efficiency, from the parts measured on 1 and 2 ranks.

    python benchmarks/scaling_model.py [--adaptive]

Each part of a step (assembly and vector work, copying J into PETSc, BoomerAMG's set-up, the
Krylov iterations) is given Amdahl's form t(P) = t1 (s + (1 - s) / P), with its share s fitted
from its times on 1 and 2 ranks, s = 2 t2 / t1 - 1 (clipped to [0, 1]). The times are those of
the 800 000-node step (``benchmarks/scaling.py step``, the machine quiet, docs/parallel.md): the
set-up and the Krylov iterations are the same PETSc solve on the replicated and on the
distributed mesh; the distributed mesh's assembly and vector work are its own, and halve
(``benchmarks/scaling.py distributed``). On this 2-core machine the two ranks also share one
memory bus, which a product with J is bound by, so the shares are upper bounds and the
efficiencies lower bounds. ``--adaptive``: the parts of an adaptive run on the distributed mesh
instead, the Fig. 3 stretch t = 100 to 103 (81 steps, 2 adaptations, 178 000 nodes;
``benchmarks/scaling.py segment``, the means of two alternations, docs/parallel.md), the
adaptations and the rest of the run (vector work, records, the restart) among them.
"""
import argparse

# seconds on 1 and 2 ranks, 800k nodes, one backward-Euler step (3 Newton solves, 12-13 Krylov
# iterations): docs/parallel.md's measurements
PARTS = {"assembly and vector work": (3.6, 1.8), "copying J": (1.0, 0.6), "BoomerAMG set-up": (1.0, 0.8),
         "Krylov": (4.6, 2.8)}

# the laboratory chute: 2 million nodes on average, twice Fig. 3's steps; Fig. 3 at dx_min = 0.5
# took 186 minutes on one rank for 102 000 nodes on average and 16 900 steps
NODE_STEP_SECONDS = 186 * 60 / (102_000 * 16_900)
LAB_NODES, LAB_STEPS = 2_000_000, 2 * 16_900


# seconds on 1 and 2 ranks of the adaptive Fig. 3 stretch (``--adaptive``)
ADAPTIVE_PARTS = {"assembly": (6.6, 3.0), "copying J": (0.83, 0.89), "BoomerAMG set-up": (1.09, 0.81),
                  "Krylov": (9.1, 5.1), "adaptations": (5.6, 4.0), "the rest": (8.45, 5.75)}


def shares(parts: dict) -> dict:
    return {k: min(1.0, max(0.0, 2 * t2 / t1 - 1)) for k, (t1, t2) in parts.items()}


def efficiency(P: int, parts: dict) -> float:
    s = shares(parts)
    t1 = sum(t for t, _ in parts.values())
    tP = sum(parts[k][0] * (s[k] + (1 - s[k]) / P) for k in parts)
    return t1 / (P * tP)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--adaptive", action="store_true", help="the parts of an adaptive run (Fig. 3's stretch)")
    parts = ADAPTIVE_PARTS if ap.parse_args().adaptive else PARTS
    s = shares(parts)
    print("fitted shares: " + ", ".join(f"{k} {v:.2f}" for k, v in s.items()))
    one = LAB_NODES * LAB_STEPS * NODE_STEP_SECONDS / 3600
    print(f"lab chute to t = 500 on one rank: {one:.0f} h")
    print("| ranks | efficiency | lab chute to t = 500 |")
    print("|---|---|---|")
    for P in (16, 64, 256, 1024):
        e = efficiency(P, parts)
        print(f"| {P} | {100 * e:.0f}% | {one / (P * e):.0f} h |")


if __name__ == "__main__":
    main()
