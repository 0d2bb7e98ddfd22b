"""Banded linear algebra of the step matrix (Numba kernels).

The track matrices are symmetric and banded: the nodes are numbered along the track, so the
half-bandwidth stays a few DOFs whatever the track length (docs/design.md, section 3). Two
storage layouts are used:

- lower band rows, ``band[j, k] = A[j + k, j]`` (k = 0 .. width - 1): the factor and the
  stiffness; the substitutions walk it row by row;
- diagonals, ``diagonals[k, j] = A[j + k, j]``: the mass, whose products are unit-stride loops
  without a carried dependence (they vectorise), with the outer diagonals' nonzeros listed once
  by :func:`diagonal_pattern`.

The damping of a discretely supported track lives in a few entries per support and is kept as a
lower-triangle COO list (:func:`coo_symv_add`).

``band_factor`` stores the reciprocal pivots ``1 / L[j, j]`` on the diagonal so that
``band_solve`` and ``influence_column`` multiply instead of divide.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["band_factor", "band_solve", "band_symv_add", "coo_symv_add", "diagonal_pattern",
           "diagonal_symv_add", "influence_column", "pattern_symv_add"]


@njit(cache=True)
def band_solve(factor, b):
    """Solve (L L^T) x = b in place; factor from :func:`band_factor` (lower band rows
    factor[j, k] = L[j + k, j] for k >= 1, factor[j, 0] = 1 / L[j, j])."""
    n, width = factor.shape
    for j in range(n):
        x = b[j] * factor[j, 0]
        b[j] = x
        top = min(width, n - j)
        for k in range(1, top):
            b[j + k] -= factor[j, k] * x
    for j in range(n - 1, -1, -1):
        s = b[j]
        top = min(width, n - j)
        for k in range(1, top):
            s -= factor[j, k] * b[j + k]
        b[j] = s * factor[j, 0]


@njit(cache=True)
def influence_column(factor, column, dof):
    """column <- K0^-1 e_dof for a column that is zero on entry, skipping the rows where the
    forward and backward sweeps have decayed below 1e-20 of their peak for a whole band;
    returns the written index range [lo, hi)."""
    n, width = factor.shape
    eps = 1e-20
    column[dof] = 1.0
    peak = 0.0
    quiet = 0
    end = n
    for j in range(dof, n):
        x = column[j] * factor[j, 0]
        column[j] = x
        ax = abs(x)
        if ax > peak:
            peak = ax
        if ax <= eps * peak:
            quiet += 1
            if quiet >= width:
                end = j + 1
                for k in range(1, min(width, n - j)):
                    column[j + k] = 0.0
                break
        else:
            quiet = 0
        top = min(width, n - j)
        for k in range(1, top):
            column[j + k] -= factor[j, k] * x
    peak = 0.0
    quiet = 0
    start = 0
    for j in range(end - 1, -1, -1):
        s = column[j]
        top = min(width, end - j)
        for k in range(1, top):
            s -= factor[j, k] * column[j + k]
        s *= factor[j, 0]
        column[j] = s
        a = abs(s)
        if a > peak:
            peak = a
        if j < dof and a <= eps * peak:
            quiet += 1
            if quiet >= width:
                start = j
                break
        else:
            quiet = 0
    return start, end


@njit(cache=True)
def diagonal_symv_add(diagonals, x, out, scale):
    """out += scale * A x for a symmetric banded A stored by diagonals, diagonals[k, j] =
    A[j + k, j] (the transpose of the lower-band-rows layout): every pass is a unit-stride loop
    without a carried dependence, so it vectorises."""
    width, n = diagonals.shape
    d0 = diagonals[0]
    for j in range(n):
        out[j] += scale * d0[j] * x[j]
    for k in range(1, width):
        dk = diagonals[k]
        for j in range(n - k):
            out[j] += scale * dk[j] * x[j + k]
        for j in range(n - k):
            out[j + k] += scale * dk[j] * x[j]


@njit(cache=True)
def diagonal_pattern(diagonals):
    """(sparse, start, index) of a matrix stored by diagonals (:func:`diagonal_symv_add`'s
    layout): sparse[k] when diagonal k holds nonzeros in fewer than a third of its entries, and
    for those the positions j of the nonzeros, index[start[k]:start[k + 1]] (ascending). A
    track's mass matrix is such: beyond the rail's own (w, theta) coupling only the support
    nodes' DOFs reach the outer diagonals."""
    width, n = diagonals.shape
    sparse = np.zeros(width, np.bool_)
    start = np.zeros(width + 1, np.int64)
    for k in range(1, width):
        count = 0
        for j in range(n - k):
            if diagonals[k, j] != 0.0:
                count += 1
        sparse[k] = 3 * count < n - k
        start[k + 1] = start[k] + (count if sparse[k] else 0)
    index = np.empty(start[width], np.int64)
    for k in range(1, width):
        if sparse[k]:
            q = start[k]
            for j in range(n - k):
                if diagonals[k, j] != 0.0:
                    index[q] = j
                    q += 1
    return sparse, start, index


@njit(cache=True)
def pattern_symv_add(diagonals, sparse, start, index, x, out):
    """out += A x as :func:`diagonal_symv_add` with scale 1, the diagonals flagged by
    :func:`diagonal_pattern` visited at their nonzeros only: every row receives the same
    nonzero terms in the same order (a dropped term is 0 * x, which changes no finite sum), so
    the result is the same bit for bit."""
    width, n = diagonals.shape
    for k in range(1, width):
        dk = diagonals[k]
        if sparse[k]:
            for q in range(start[k], start[k + 1]):
                j = index[q]
                out[j] += dk[j] * x[j + k]
            for q in range(start[k], start[k + 1]):
                j = index[q]
                out[j + k] += dk[j] * x[j]
        else:
            for j in range(n - k):
                out[j] += dk[j] * x[j + k]
            for j in range(n - k):
                out[j + k] += dk[j] * x[j]


@njit(cache=True)
def band_symv_add(band, x, out, scale):
    """out += scale * A x for symmetric A in lower band rows band[j, k] = A[j + k, j]."""
    n, width = band.shape
    for j in range(n):
        xj = x[j]
        acc = band[j, 0] * xj
        top = min(width, n - j)
        for k in range(1, top):
            a = band[j, k]
            out[j + k] += scale * a * xj
            acc += a * x[j + k]
        out[j] += scale * acc


@njit(cache=True)
def coo_symv_add(rows, cols, values, x, out):
    """out += A x for symmetric A given by its lower-triangle entries (rows >= cols).

    The track damping lives only in the pads, ballast and subgrade of the supports (a few
    entries per sleeper), so this costs far less than a band product."""
    for e in range(values.size):
        r = rows[e]
        c = cols[e]
        a = values[e]
        out[r] += a * x[c]
        if r != c:
            out[c] += a * x[r]


@njit(cache=True)
def band_factor(band):
    """Banded Cholesky of A given as lower band rows (band[j, k] = A[j + k, j]); returns the
    factor in the same layout with the reciprocal 1 / L[j, j] on the diagonal (the
    substitutions multiply instead of divide) and a success flag."""
    n, width = band.shape
    factor = band.copy()
    for j in range(n):
        d = factor[j, 0]
        if d <= 0.0:
            return factor, False
        d = np.sqrt(d)
        factor[j, 0] = d
        top = min(width, n - j)
        for k in range(1, top):
            factor[j, k] /= d
        for k in range(1, top):
            lk = factor[j, k]
            for m in range(k, top):
                factor[j + k, m - k] -= lk * factor[j, m]
    for j in range(n):
        factor[j, 0] = 1.0 / factor[j, 0]
    return factor, True
