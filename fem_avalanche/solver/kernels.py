"""Compiled, threaded kernels of the P1 assembly and of its matrix-vector products (numba).

The transport blocks of the Jacobian are sums over elements of local 3x3 entries,

    hh[a, b, e] = (alpha / phi) g_e S_ab,e + s_a,e g_h,e / 3,    hA[a, b, e] = s_a,e g_A,e / 3,

(S the element stiffness |K| grad phi_a . grad phi_b, s the transport test weights, g = h^3 A+
at the centroid). ``transport_blocks`` computes each entry where it is summed: every CSR slot of
the node graph gathers the local entries that fall on it (``slot_entries``), so the threads never
write to the same place and the result is the same in every run and on any number of threads.
The slots' entry lists come from the sort that builds the pattern (``assembly.P1System``).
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


@njit(cache=True)
def transport_scattered(pos, S, s, c_g, g_h, g_A, n):
    """The transport blocks where g's derivatives differ by vertex (a Gauss rule's): over the local
    entries (a, b, e) in ``scattered_sums``' order, hh += c_g[e] S[a, b, e] + s[a, e] g_h[b, e] and
    hA += s[a, e] g_A[b, e] at pos; g_h, g_A: (3, ne), d g_e / d u_b."""
    ne = c_g.shape[0]
    hh = np.zeros(n)
    hA = np.zeros(n)
    for a in range(3):
        for b in range(3):
            base = (3 * a + b) * ne
            for e in range(ne):
                k = pos[base + e]
                w = s[a, e]
                hh[k] += c_g[e] * S[a, b, e] + w * g_h[b, e]
                hA[k] += w * g_A[b, e]
    return hh, hA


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


@njit(parallel=True, cache=True)
def gauss_reaction(h, A, t, Gx, area, d0, beta, phi, w, jacobian):
    """The reaction by a Gauss rule (points phi: (3, nq) basis values, weights w for |T| = 1/2):
    per element e, F[a, e] = int_e f phi_a, AA[a, b, e] = int_e f_A phi_b phi_a and
    Ah[a, b, e] = int_e (f_h phi_b + f_hx d_x phi_b) phi_a, with f = f0(A, h) + h_x q(A) and the
    element's h_x = sum_b Gx[b, e] h_b. d0: one value, or one per dof (interpolated). Without
    ``jacobian`` only F (AA and Ah are then empty)."""
    ne, nq = t.shape[1], w.shape[0]
    F = np.empty((3, ne))
    AA = np.empty((3, 3, ne if jacobian else 0))
    Ah = np.empty((3, 3, ne if jacobian else 0))
    per_dof = d0.shape[0] > 1
    for e in prange(ne):
        # sums over the points in scalars, each entry written once: AA and int f_h phi_b phi_a
        # are symmetric (six sums each), and int f_hx d_x phi_b phi_a = Gx_b int f_hx phi_a
        i0, i1, i2 = t[0, e], t[1, e], t[2, e]
        hx = Gx[0, e] * h[i0] + Gx[1, e] * h[i1] + Gx[2, e] * h[i2]
        F0 = F1 = F2 = 0.0
        S00 = S01 = S02 = S11 = S12 = S22 = 0.0
        T00 = T01 = T02 = T11 = T12 = T22 = 0.0
        U0 = U1 = U2 = 0.0
        for q in range(nq):
            p0, p1, p2 = phi[0, q], phi[1, q], phi[2, q]
            hq = p0 * h[i0] + p1 * h[i1] + p2 * h[i2]
            Aq = p0 * A[i0] + p1 * A[i1] + p2 * A[i2]
            dq = p0 * d0[i0] + p1 * d0[i1] + p2 * d0[i2] if per_dof else d0[0]
            f0, f0_A, f0_h, qq, q_A = _reaction(Aq, hq, dq, beta)
            wq = 2.0 * area[e] * w[q]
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
        F[0, e], F[1, e], F[2, e] = F0, F1, F2
        if jacobian:
            AA[0, 0, e], AA[0, 1, e], AA[0, 2, e] = S00, S01, S02
            AA[1, 0, e], AA[1, 1, e], AA[1, 2, e] = S01, S11, S12
            AA[2, 0, e], AA[2, 1, e], AA[2, 2, e] = S02, S12, S22
            g0, g1, g2 = Gx[0, e], Gx[1, e], Gx[2, e]
            Ah[0, 0, e], Ah[0, 1, e], Ah[0, 2, e] = T00 + g0 * U0, T01 + g1 * U0, T02 + g2 * U0
            Ah[1, 0, e], Ah[1, 1, e], Ah[1, 2, e] = T01 + g0 * U1, T11 + g1 * U1, T12 + g2 * U1
            Ah[2, 0, e], Ah[2, 1, e], Ah[2, 2, e] = T02 + g0 * U2, T12 + g1 * U2, T22 + g2 * U2
    return F, AA, Ah


@njit(parallel=True, cache=True)
def gauss_mobility(h, A, t, phi, w):
    """The element mean of g = h^3 A+ by a Gauss rule (weights w for |T| = 1/2), and its
    derivatives in the vertex values: (ne,), (3, ne), (3, ne)."""
    ne, nq = t.shape[1], w.shape[0]
    g = np.empty(ne)
    g_h = np.empty((3, ne))
    g_A = np.empty((3, ne))
    for e in prange(ne):
        i0, i1, i2 = t[0, e], t[1, e], t[2, e]
        ge = h0 = h1 = h2 = a0 = a1 = a2 = 0.0
        for q in range(nq):
            p0, p1, p2 = phi[0, q], phi[1, q], phi[2, q]
            gq, ghq, gAq = _mobility(p0 * h[i0] + p1 * h[i1] + p2 * h[i2], p0 * A[i0] + p1 * A[i1] + p2 * A[i2])
            wq = 2.0 * w[q]
            ge += wq * gq
            h0 += wq * ghq * p0
            h1 += wq * ghq * p1
            h2 += wq * ghq * p2
            a0 += wq * gAq * p0
            a1 += wq * gAq * p1
            a2 += wq * gAq * p2
        g[e] = ge
        g_h[0, e], g_h[1, e], g_h[2, e] = h0, h1, h2
        g_A[0, e], g_A[1, e], g_A[2, e] = a0, a1, a2
    return g, g_h, g_A
