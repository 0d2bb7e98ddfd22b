"""Banded linear algebra of the step matrix (Numba kernels).

The track matrices are symmetric and banded: the nodes are numbered along the track, so the
half-bandwidth stays a few DOFs whatever the track length (docs/design.md, section 3). Two
storage layouts are used:

- lower band rows, ``band[j, k] = A[j + k, j]`` (k = 0 .. width - 1): the factor and the
  stiffness; the substitutions walk it row by row;
- diagonals, ``diagonals[k, j] = A[j + k, j]``: the mass, whose products are unit-stride loops
  without a carried dependence (they vectorise), with the outer diagonals' nonzeros listed once
  by :func:`diagonal_pattern`; or by rows (:func:`diagonal_rows_symv_add`), which vectorises
  across rows and keeps each row's sum in a register (the bands of width 6 and 8).

The damping of a discretely supported track lives in a few entries per support and is kept as a
lower-triangle COO list (:func:`coo_symv_add`), or by rows (:func:`row_gather`) for the forward
pass that adds it row by row before substituting the row (:func:`band_forward_gather`).

The substitutions work row by row (:func:`band_forward`, :func:`band_back_substitute`): a row
takes its terms in the order a column sweep would subtract them, so either form gives the same
numbers bit for bit, and the rows' independent work overlaps the chain that links them.

``band_factor`` stores the reciprocal pivots ``1 / L[j, j]`` on the diagonal so that
``band_solve`` and ``influence_column`` multiply instead of divide.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["band_back_substitute", "band_factor", "band_forward", "band_forward_gather",
           "band_solve", "band_symv_add", "coo_symv_add", "diagonal_pattern",
           "diagonal_rows_symv_add", "diagonal_symv_add", "empty_diagonals", "influence_column",
           "pattern_symv_add", "row_gather"]


@njit(cache=True)
def band_solve(factor, b):
    """Solve (L L^T) x = b in place; factor from :func:`band_factor` (lower band rows
    factor[j, k] = L[j + k, j] for k >= 1, factor[j, 0] = 1 / L[j, j])."""
    band_forward(factor, b)
    band_back_substitute(factor, b)


@njit(cache=True)
def band_forward(factor, b):
    """Solve L z = b in place (the first half of :func:`band_solve`), row by row:
    z_i = (b_i - sum_j L_ij z_j) / L_ii with the terms in ascending j, the order in which a
    column sweep (b[j + k] -= L[j + k, j] z_j) subtracts them, so either form gives the same
    numbers bit for bit. A band of width 6 or 8 (the one- and two-rail tracks: half bandwidth
    5 and 7) takes straight-line code for its inner rows."""
    band_forward_gather(factor, b, _NO_ROWS, _NO_SOURCE, _NO_VALUE, b)


@njit(cache=True)
def band_forward_gather(factor, b, start, source, value, x):
    """b_i += sum_q value[q] x[source[q]] for q in [start[i], start[i + 1]) (a product in the
    row form of :func:`row_gather`; start of size 0: none), then the forward substitution of
    row i as :func:`band_forward`: one pass for a right-hand side's last product and L z = b.
    x must not be b unless start is empty."""
    n, width = factor.shape
    gather = start.size > 0
    for i in range(n):
        s = b[i]
        if gather:
            for q in range(start[i], start[i + 1]):
                s += value[q] * x[source[q]]
        if width == 6 and i >= 5:
            s -= factor[i - 5, 5] * b[i - 5]
            s -= factor[i - 4, 4] * b[i - 4]
            s -= factor[i - 3, 3] * b[i - 3]
            s -= factor[i - 2, 2] * b[i - 2]
            s -= factor[i - 1, 1] * b[i - 1]
        elif width == 8 and i >= 7:
            s -= factor[i - 7, 7] * b[i - 7]
            s -= factor[i - 6, 6] * b[i - 6]
            s -= factor[i - 5, 5] * b[i - 5]
            s -= factor[i - 4, 4] * b[i - 4]
            s -= factor[i - 3, 3] * b[i - 3]
            s -= factor[i - 2, 2] * b[i - 2]
            s -= factor[i - 1, 1] * b[i - 1]
        else:
            for j in range(max(0, i - width + 1), i):
                s -= factor[j, i - j] * b[j]
        b[i] = s * factor[i, 0]


@njit(cache=True)
def band_back_substitute(factor, b):
    """Solve L^T x = z in place (the second half of :func:`band_solve`): x_j = (z_j -
    sum_k L[j + k, j] x_(j + k)) / L_jj, k ascending; straight-line code for the inner rows of
    a band of width 6 or 8."""
    n, width = factor.shape
    for j in range(n - 1, -1, -1):
        s = b[j]
        if width == 6 and j + 5 < n:
            s -= factor[j, 1] * b[j + 1]
            s -= factor[j, 2] * b[j + 2]
            s -= factor[j, 3] * b[j + 3]
            s -= factor[j, 4] * b[j + 4]
            s -= factor[j, 5] * b[j + 5]
        elif width == 8 and j + 7 < n:
            s -= factor[j, 1] * b[j + 1]
            s -= factor[j, 2] * b[j + 2]
            s -= factor[j, 3] * b[j + 3]
            s -= factor[j, 4] * b[j + 4]
            s -= factor[j, 5] * b[j + 5]
            s -= factor[j, 6] * b[j + 6]
            s -= factor[j, 7] * b[j + 7]
        else:
            top = min(width, n - j)
            for k in range(1, top):
                s -= factor[j, k] * b[j + k]
        b[j] = s * factor[j, 0]


_NO_ROWS = np.zeros(0, np.int64)
_NO_SOURCE = np.zeros(0, np.int64)
_NO_VALUE = np.zeros(0)


@njit(cache=True)
def row_gather(rows, cols, values, n):
    """Row form (start, source, value) of the symmetric COO product :func:`coo_symv_add`:
    row i receives value[q] * x[source[q]] for q in [start[i], start[i + 1]) in the order the
    COO loop adds them (by entry), so a row pass reproduces it bit for bit."""
    count = np.zeros(n + 1, np.int64)
    for e in range(values.size):
        count[rows[e] + 1] += 1
        if rows[e] != cols[e]:
            count[cols[e] + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    source = np.empty(start[n], np.int64)
    value = np.empty(start[n])
    for e in range(values.size):
        r = rows[e]
        col = cols[e]
        source[fill[r]] = col
        value[fill[r]] = values[e]
        fill[r] += 1
        if r != col:
            source[fill[col]] = r
            value[fill[col]] = values[e]
            fill[col] += 1
    return start, source, value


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
def diagonal_rows_symv_add(diagonals, empty, x, out):
    """out += (A - diag(A)) x for a symmetric A stored by diagonals (diagonals[k, j] =
    A[j + k, j]), row by row: row i adds, for k = 1 .. width - 1, diagonals[k, i] x[i + k] and
    then diagonals[k, i - k] x[i - k], the order in which :func:`diagonal_symv_add` (after its
    main diagonal) and :func:`pattern_symv_add` add them, so the result is theirs bit for bit
    (pattern_symv_add's dropped terms are 0 * x, which changes no finite sum). empty[k]: the
    diagonal k holds only zeros (:func:`empty_diagonals`).

    A band of width 6 or 8 (the one- and two-rail tracks) takes straight-line code for its inner
    rows, written over views so that every index is the loop's own: the loop then vectorises
    across rows, and each row's sum stays in a register instead of being read and written once
    per diagonal as the diagonal passes do (0.6x their time on the two-rail track's mass). The
    two-rail track's mass has no entries two rows off the diagonal (its support node orders
    ballast, seat, rail, rail, seat, ballast), and a band of width 8 with diagonal 2 empty
    skips it (0.8x)."""
    width, n = diagonals.shape
    inner = min(width - 1, n)
    end = max(n - width + 1, inner)
    count = end - inner
    rows = out[inner:]
    if width == 6:
        u1 = diagonals[1, inner:]
        xu1 = x[inner + 1:]
        l1 = diagonals[1, inner - 1:]
        xl1 = x[inner - 1:]
        u2 = diagonals[2, inner:]
        xu2 = x[inner + 2:]
        l2 = diagonals[2, inner - 2:]
        xl2 = x[inner - 2:]
        u3 = diagonals[3, inner:]
        xu3 = x[inner + 3:]
        l3 = diagonals[3, inner - 3:]
        xl3 = x[inner - 3:]
        u4 = diagonals[4, inner:]
        xu4 = x[inner + 4:]
        l4 = diagonals[4, inner - 4:]
        xl4 = x[inner - 4:]
        u5 = diagonals[5, inner:]
        xu5 = x[inner + 5:]
        l5 = diagonals[5, inner - 5:]
        xl5 = x[inner - 5:]
        for j in range(count):
            s = rows[j]
            s += u1[j] * xu1[j]
            s += l1[j] * xl1[j]
            s += u2[j] * xu2[j]
            s += l2[j] * xl2[j]
            s += u3[j] * xu3[j]
            s += l3[j] * xl3[j]
            s += u4[j] * xu4[j]
            s += l4[j] * xl4[j]
            s += u5[j] * xu5[j]
            s += l5[j] * xl5[j]
            rows[j] = s
    elif width == 8 and empty[2]:
        u1 = diagonals[1, inner:]
        xu1 = x[inner + 1:]
        l1 = diagonals[1, inner - 1:]
        xl1 = x[inner - 1:]
        u3 = diagonals[3, inner:]
        xu3 = x[inner + 3:]
        l3 = diagonals[3, inner - 3:]
        xl3 = x[inner - 3:]
        u4 = diagonals[4, inner:]
        xu4 = x[inner + 4:]
        l4 = diagonals[4, inner - 4:]
        xl4 = x[inner - 4:]
        u5 = diagonals[5, inner:]
        xu5 = x[inner + 5:]
        l5 = diagonals[5, inner - 5:]
        xl5 = x[inner - 5:]
        u6 = diagonals[6, inner:]
        xu6 = x[inner + 6:]
        l6 = diagonals[6, inner - 6:]
        xl6 = x[inner - 6:]
        u7 = diagonals[7, inner:]
        xu7 = x[inner + 7:]
        l7 = diagonals[7, inner - 7:]
        xl7 = x[inner - 7:]
        for j in range(count):
            s = rows[j]
            s += u1[j] * xu1[j]
            s += l1[j] * xl1[j]
            s += u3[j] * xu3[j]
            s += l3[j] * xl3[j]
            s += u4[j] * xu4[j]
            s += l4[j] * xl4[j]
            s += u5[j] * xu5[j]
            s += l5[j] * xl5[j]
            s += u6[j] * xu6[j]
            s += l6[j] * xl6[j]
            s += u7[j] * xu7[j]
            s += l7[j] * xl7[j]
            rows[j] = s
    elif width == 8:
        u1 = diagonals[1, inner:]
        xu1 = x[inner + 1:]
        l1 = diagonals[1, inner - 1:]
        xl1 = x[inner - 1:]
        u2 = diagonals[2, inner:]
        xu2 = x[inner + 2:]
        l2 = diagonals[2, inner - 2:]
        xl2 = x[inner - 2:]
        u3 = diagonals[3, inner:]
        xu3 = x[inner + 3:]
        l3 = diagonals[3, inner - 3:]
        xl3 = x[inner - 3:]
        u4 = diagonals[4, inner:]
        xu4 = x[inner + 4:]
        l4 = diagonals[4, inner - 4:]
        xl4 = x[inner - 4:]
        u5 = diagonals[5, inner:]
        xu5 = x[inner + 5:]
        l5 = diagonals[5, inner - 5:]
        xl5 = x[inner - 5:]
        u6 = diagonals[6, inner:]
        xu6 = x[inner + 6:]
        l6 = diagonals[6, inner - 6:]
        xl6 = x[inner - 6:]
        u7 = diagonals[7, inner:]
        xu7 = x[inner + 7:]
        l7 = diagonals[7, inner - 7:]
        xl7 = x[inner - 7:]
        for j in range(count):
            s = rows[j]
            s += u1[j] * xu1[j]
            s += l1[j] * xl1[j]
            s += u2[j] * xu2[j]
            s += l2[j] * xl2[j]
            s += u3[j] * xu3[j]
            s += l3[j] * xl3[j]
            s += u4[j] * xu4[j]
            s += l4[j] * xl4[j]
            s += u5[j] * xu5[j]
            s += l5[j] * xl5[j]
            s += u6[j] * xu6[j]
            s += l6[j] * xl6[j]
            s += u7[j] * xu7[j]
            s += l7[j] * xl7[j]
            rows[j] = s
    else:
        inner = end = n
    for i in range(inner):
        _diagonal_row_add(diagonals, x, out, i)
    for i in range(end, n):
        _diagonal_row_add(diagonals, x, out, i)


@njit(cache=True)
def empty_diagonals(diagonals):
    """empty[k]: diagonal k of a matrix stored by diagonals holds only zeros (the flags of
    :func:`diagonal_rows_symv_add`)."""
    width, n = diagonals.shape
    empty = np.ones(width, np.bool_)
    for k in range(width):
        for j in range(n - k):
            if diagonals[k, j] != 0.0:
                empty[k] = False
                break
    return empty


@njit(cache=True)
def _diagonal_row_add(diagonals, x, out, i):
    """Row i of :func:`diagonal_rows_symv_add`, any row (the terms beyond the matrix left out)."""
    width, n = diagonals.shape
    s = out[i]
    for k in range(1, width):
        if i + k < n:
            s += diagonals[k, i] * x[i + k]
        if i - k >= 0:
            s += diagonals[k, i - k] * x[i - k]
    out[i] = s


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
