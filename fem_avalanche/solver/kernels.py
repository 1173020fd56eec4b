"""Compiled, threaded kernels of the P1 assembly and of its matrix-vector products (numba).

The transport blocks of the Jacobian are sums over elements of local 3x3 entries,

    hh[a, b, e] = (alpha / phi) g_e S_ab,e + s_a,e g_h,e / 3,    hA[a, b, e] = s_a,e g_A,e / 3,

(S the element stiffness |K| grad phi_a . grad phi_b, s the transport test weights, g = h^3 A+
at the centroid). ``transport_blocks`` computes each entry where it is summed: every CSR slot of
the node graph gathers the local entries that fall on it (``slot_entries``), so the threads never
write to the same place and the result is the same in every run and on any number of threads.
The slots' entry lists come from the sort that builds the pattern (``assembly.P1System``).
The Gauss rules' terms (``gauss_assembly``) are summed in one serial pass over the elements instead.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from .model import mobility, reaction_terms


@njit(parallel=True, cache=True)
def transport_blocks(starts, elem, vert, S, s, c_g, gh3, gA3):
    """(hh, hA) data on the CSR pattern: slot k sums the local entries j = starts[k] .. starts[k + 1]
    - 1, entry j being (a, b, e) = (vert[j], ., elem[j]) with stiffness S[j] = |K| grad phi_a .
    grad phi_b (all three gathered in slot order once per mesh: ``slot_entries``). s: (3, ne)
    test weights; c_g = (alpha / phi) g per element; gh3, gA3 = g_h / 3, g_A / 3 per element."""
    nnz = starts.shape[0] - 1
    hh = np.empty(nnz)
    hA = np.empty(nnz)
    for k in prange(nnz):
        x = 0.0
        y = 0.0
        for j in range(starts[k], starts[k + 1]):
            e = elem[j]
            w = s[vert[j], e]
            x += S[j] * c_g[e] + w * gh3[e]
            y += w * gA3[e]
        hh[k] = x
        hA[k] = y
    return hh, hA


@njit(parallel=True, cache=True)
def block_matvec(indptr, indices, hh, hA, Ah, AA, xh, xA):
    """(hh xh + hA xA, Ah xh + AA xA) for four CSR blocks on one pattern (indptr, indices): one
    pass over the pattern, threaded over rows. Each product sums its row in order from 0, as
    scipy's csr_matvec does, so the result is scipy's to the bit."""
    n = indptr.shape[0] - 1
    y = np.empty(2 * n)
    for i in prange(n):
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        for jj in range(indptr[i], indptr[i + 1]):
            j = indices[jj]
            s1 += hh[jj] * xh[j]
            s2 += hA[jj] * xA[j]
            s3 += Ah[jj] * xh[j]
            s4 += AA[jj] * xA[j]
        y[i] = s1 + s2
        y[n + i] = s3 + s4
    return y


@njit(parallel=True, cache=True)
def csr_matvec(indptr, indices, data, x):
    """K x for the CSR matrix (indptr, indices, data), threaded over rows; scipy's bits (each row
    summed in order from 0)."""
    n = indptr.shape[0] - 1
    y = np.empty(n)
    for i in prange(n):
        s = 0.0
        for jj in range(indptr[i], indptr[i + 1]):
            s += data[jj] * x[indices[jj]]
        y[i] = s
    return y


@njit(parallel=True, cache=True)
def gathered_sums(starts, entries, w, n):
    """out[i] = the sum of w[entries[j]], j = starts[i] .. starts[i + 1] - 1, in that order, threaded
    (the same bits on any number of threads): with ``entries`` the stable sort of an index array,
    np.bincount(index, w)'s bits; with a CSR pattern's slot order, its data from local entries."""
    out = np.empty(n)
    for i in prange(n):
        s = 0.0
        for j in range(starts[i], starts[i + 1]):
            s += w[entries[j]]
        out[i] = s
    return out


@njit(cache=True)
def scattered_sums(pos, w, n):
    """np.bincount(pos, w, minlength=n) to the bit (the same order), without its checks. Serial:
    summing element-local entries onto a pattern is memory-bound, and on this 2-core machine a
    threaded gather over the slots was slower than this one pass (benchmarks/jacobian_parts.py)."""
    out = np.zeros(n)
    for i in range(pos.shape[0]):
        out[pos[i]] += w[i]
    return out


@njit(parallel=True, cache=True)
def row_scaled(indptr, c, data):
    """The data of diag(c) K for the CSR matrix (indptr, data), threaded over rows."""
    out = np.empty(data.shape[0])
    for i in prange(indptr.shape[0] - 1):
        for jj in range(indptr[i], indptr[i + 1]):
            out[jj] = c[i] * data[jj]
    return out


def slot_entries(order: np.ndarray, S: np.ndarray):
    """For ``transport_blocks``: the element, the vertex a and the stiffness S[a, b, e] of each
    local entry i = (3 a + b) ne + e, in the slot order ``order``. Gathered once per mesh, so that
    the kernel streams them instead of dividing indices (two integer divisions an entry cost more
    than the sums)."""
    ne = S.shape[2]
    return ((order % ne).astype(np.int32), (order // (3 * ne)).astype(np.int8), S.reshape(-1)[order])


# The model's own g = h^3 A+ and lumped reaction (model.py), compiled for the loops below.
# numba's cache is keyed on this file alone: after editing model.mobility or
# model.reaction_terms, delete __pycache__/kernels.*.nb[ic], or the cached kernels keep the old
# functions (a fresh install or CI has no cache).
_mobility = njit(mobility)
_reaction = njit(reaction_terms)


@njit(parallel=True, cache=True)
def reaction_nodal(A, h, d0, beta):
    """``model.reaction_terms`` at every dof, threaded: (f0, f0_A, f0_h, q, q_A). d0: one value,
    or one per dof."""
    n = A.shape[0]
    f0, f0_A, f0_h, q, q_A = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    per_dof = d0.shape[0] > 1
    for i in prange(n):
        f0[i], f0_A[i], f0_h[i], q[i], q_A[i] = _reaction(A[i], h[i], d0[i] if per_dof else d0[0], beta)
    return f0, f0_A, f0_h, q, q_A


@njit(parallel=True, cache=True)
def element_terms(h, A, t, G, area, alpha, inv_phi):
    """Per element e: g, g_h, g_A at the centroid, and the transport test weights
    s[a, e] = |K| alpha (grad h . grad phi_a / phi - d_x phi_a). t: (3, ne) dofs; G: (3, 2, ne);
    inv_phi: one value, or one per element."""
    ne = t.shape[1]
    g = np.empty(ne)
    g_h = np.empty(ne)
    g_A = np.empty(ne)
    s = np.empty((3, ne))
    per_element = inv_phi.shape[0] > 1
    for e in prange(ne):
        h0, h1, h2 = h[t[0, e]], h[t[1, e]], h[t[2, e]]
        gx = h0 * G[0, 0, e] + h1 * G[1, 0, e] + h2 * G[2, 0, e]
        gy = h0 * G[0, 1, e] + h1 * G[1, 1, e] + h2 * G[2, 1, e]
        ge, ghe, gAe = _mobility((h0 + h1 + h2) / 3.0, (A[t[0, e]] + A[t[1, e]] + A[t[2, e]]) / 3.0)
        g[e], g_h[e], g_A[e] = ge, ghe, gAe
        ip = inv_phi[e] if per_element else inv_phi[0]
        w = alpha * area[e]
        for a in range(3):
            s[a, e] = w * ((gx * G[a, 0, e] + gy * G[a, 1, e]) * ip - G[a, 0, e])
    return g, g_h, g_A, s


@njit(cache=True)
def gauss_assembly(h, A, t, G, area, alpha, inv_phi, d0, beta, rule_g, rule_f, pos, laplace, reaction, jacobian):
    """The terms that the Gauss rules integrate, element by element, each summed where it falls:

        F_h[a] += g_e s_a,              g_e = (1/|K|) int_K h^3 A+ (rule_g),
        F_r[a] += int_K f phi_a          (rule_f; only with ``reaction``),
        hh[a, b] += (alpha / phi) g_e S_ab + s_a dg_e/dh_b,   hA[a, b] += s_a dg_e/dA_b,
        Ah[a, b] -= int_K (f_h phi_b + f_hx d_x phi_b) phi_a,   AA = laplace - sum int_K f_A phi_b phi_a,

    with f = f0(A, h) + h_x q(A) (the element's h_x), s_a = |K| alpha (grad h . grad phi_a / phi -
    d_x phi_a), S_ab = |K| grad phi_a . grad phi_b. Rules (phi, w): the P1 basis at the points,
    (3, nq), and weights for |T| = 1/2; pos[(3 a + b) ne + e]: the CSR slot of each local entry;
    t: (3, ne) dofs; G: (3, 2, ne) gradients; inv_phi: one value or one per element; d0: one value
    or one per dof (interpolated). Returns (F_h, F_r, hh, hA, Ah, AA); without ``jacobian`` the
    blocks are empty, without ``reaction`` F_r, Ah and AA.

    One serial pass, written out in scalars: it writes each element's entries near each other,
    where element blocks from a threaded kernel are written out and read back, and its bits are
    the same on any number of threads. Written out in scalars: with helper functions for the two rules it was slower
    (docs/notes/2026-12-24-fig3-step-cost.md)."""
    ne, n, nnz = t.shape[1], h.shape[0], laplace.shape[0]
    m, mr = (nnz, nnz if reaction else 0) if jacobian else (0, 0)
    Fh, Fr = np.zeros(n), np.zeros(n if reaction else 0)
    hh, hA, Ah = np.zeros(m), np.zeros(m), np.zeros(mr)
    AA = laplace.copy() if reaction and jacobian else np.zeros(0)
    per_dof, per_element = d0.shape[0] > 1, inv_phi.shape[0] > 1
    (pg, wg), (pf, wf) = rule_g, rule_f
    g_h, g_A, s = np.empty(3), np.empty(3), np.empty(3)
    RA, Rh = np.empty((3, 3)), np.empty((3, 3))
    for e in range(ne):
        i0, i1, i2 = t[0, e], t[1, e], t[2, e]
        h0, h1, h2, A0, A1, A2 = h[i0], h[i1], h[i2], A[i0], A[i1], A[i2]
        hx = h0 * G[0, 0, e] + h1 * G[1, 0, e] + h2 * G[2, 0, e]
        hy = h0 * G[0, 1, e] + h1 * G[1, 1, e] + h2 * G[2, 1, e]
        ip = inv_phi[e] if per_element else inv_phi[0]
        ar = area[e]
        for a in range(3):
            s[a] = alpha * ar * ((hx * G[a, 0, e] + hy * G[a, 1, e]) * ip - G[a, 0, e])
        ge = 0.0  # the mobility's element mean, and its derivatives in the vertex values
        g_h[0] = g_h[1] = g_h[2] = g_A[0] = g_A[1] = g_A[2] = 0.0
        for q in range(wg.shape[0]):
            p0, p1, p2 = pg[0, q], pg[1, q], pg[2, q]
            gq, ghq, gAq = _mobility(p0 * h0 + p1 * h1 + p2 * h2, p0 * A0 + p1 * A1 + p2 * A2)
            wq = 2.0 * wg[q]
            ge += wq * gq
            g_h[0] += wq * ghq * p0
            g_h[1] += wq * ghq * p1
            g_h[2] += wq * ghq * p2
            g_A[0] += wq * gAq * p0
            g_A[1] += wq * gAq * p1
            g_A[2] += wq * gAq * p2
        Fh[i0] += ge * s[0]
        Fh[i1] += ge * s[1]
        Fh[i2] += ge * s[2]
        if reaction:
            # sums over the points in scalars: int f_A phi_b phi_a and int f_h phi_b phi_a are
            # symmetric (six sums each), and int f_hx d_x phi_b phi_a = d_x phi_b int f_hx phi_a
            F0 = F1 = F2 = 0.0
            S00 = S01 = S02 = S11 = S12 = S22 = 0.0
            T00 = T01 = T02 = T11 = T12 = T22 = 0.0
            U0 = U1 = U2 = 0.0
            for q in range(wf.shape[0]):
                p0, p1, p2 = pf[0, q], pf[1, q], pf[2, q]
                dq = p0 * d0[i0] + p1 * d0[i1] + p2 * d0[i2] if per_dof else d0[0]
                f0, f0_A, f0_h, qq, q_A = _reaction(p0 * A0 + p1 * A1 + p2 * A2, p0 * h0 + p1 * h1 + p2 * h2, dq,
                                                    beta)
                wq = 2.0 * ar * wf[q]
                fv = wq * (f0 + hx * qq)
                F0 += fv * p0
                F1 += fv * p1
                F2 += fv * p2
                if jacobian:
                    fA, fh, fx = wq * (f0_A + hx * q_A), wq * f0_h, wq * qq
                    S00 += fA * p0 * p0
                    S01 += fA * p0 * p1
                    S02 += fA * p0 * p2
                    S11 += fA * p1 * p1
                    S12 += fA * p1 * p2
                    S22 += fA * p2 * p2
                    T00 += fh * p0 * p0
                    T01 += fh * p0 * p1
                    T02 += fh * p0 * p2
                    T11 += fh * p1 * p1
                    T12 += fh * p1 * p2
                    T22 += fh * p2 * p2
                    U0 += fx * p0
                    U1 += fx * p1
                    U2 += fx * p2
            Fr[i0] += F0
            Fr[i1] += F1
            Fr[i2] += F2
            if jacobian:
                g0, g1, g2 = G[0, 0, e], G[1, 0, e], G[2, 0, e]
                RA[0, 0], RA[0, 1], RA[0, 2] = S00, S01, S02
                RA[1, 0], RA[1, 1], RA[1, 2] = S01, S11, S12
                RA[2, 0], RA[2, 1], RA[2, 2] = S02, S12, S22
                Rh[0, 0], Rh[0, 1], Rh[0, 2] = T00 + g0 * U0, T01 + g1 * U0, T02 + g2 * U0
                Rh[1, 0], Rh[1, 1], Rh[1, 2] = T01 + g0 * U1, T11 + g1 * U1, T12 + g2 * U1
                Rh[2, 0], Rh[2, 1], Rh[2, 2] = T02 + g0 * U2, T12 + g1 * U2, T22 + g2 * U2
                # the reaction's entries in a loop of their own: with all four blocks in one
                # loop the pass took 1.5x as long
                for a in range(3):
                    for b in range(3):
                        k = pos[(3 * a + b) * ne + e]
                        AA[k] -= RA[a, b]
                        Ah[k] -= Rh[a, b]
        if jacobian:
            c = alpha * ip * ge
            for a in range(3):
                for b in range(3):
                    k = pos[(3 * a + b) * ne + e]
                    hh[k] += c * ar * (G[a, 0, e] * G[b, 0, e] + G[a, 1, e] * G[b, 1, e]) + s[a] * g_h[b]
                    hA[k] += s[a] * g_A[b]
    return Fh, Fr, hh, hA, Ah, AA
