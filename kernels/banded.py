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

import math

import numpy as np
from numba import njit

__all__ = ["band_back_substitute", "band_factor", "band_forward", "band_forward_gather",
           "band_solve", "band_symv_add", "coo_symv_add", "diagonal_pattern",
           "diagonal_rows_symv_add", "diagonal_symv_add", "empty_diagonals", "influence_column",
           "pattern_symv_add", "row_gather"]


def _noalias_option() -> dict:
    """``{"_noalias": True}`` where this Numba has the compiler flag ``noalias`` (it marks every
    pointer argument of the compiled function as not aliasing any other; Numba sets it for the
    kernels of its parallel loops), registered as an njit option of the CPU target; ``{}``
    where it has not (the functions then compile without it: the same results, slower).

    The batched kernel's unrolled row pass (``batched._rhs_and_forward_fast``) writes its rows
    of y and the q_m, q_c rings while it reads them and u, v, a, all separate allocations of
    ``batched.run_smw_batch``; without the flag LLVM guards each row's vectorised loop over the
    runs with about fifteen pointer-overlap checks and register spills (measured, standard
    track, R = 16: 9.2 -> 7.2 us per realisation-step for the pass, results bit-identical)."""
    try:
        from numba.core import compiler, cpu, options
        if "noalias" not in compiler.Flags.options:
            return {}
        if not isinstance(getattr(cpu.CPUTargetOptions, "_noalias", None),
                          options.TargetOptions.Mapping):
            cpu.CPUTargetOptions._noalias = options.TargetOptions.Mapping("noalias")
    except (ImportError, AttributeError, TypeError):
        return {}
    return {"_noalias": True}


NOALIAS = _noalias_option()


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
    x must not be b unless start is empty.

    The inner rows of a band of width 6 or 8 take straight-line code whose indices only add to
    the loop's (row i + 5 from rows i ... i + 4): Numba checks every index that may be negative
    at run time, and written with i - 5 ... i - 1 the same arithmetic ran 1.6x slower (one- and
    two-rail tracks, benchmarks/bench_kernel.py)."""
    n, width = factor.shape
    gather = start.size > 0
    inner = width if width == 6 or width == 8 else n + 1
    for i in range(min(inner - 1, n)):
        s = b[i]
        if gather:
            for q in range(start[i], start[i + 1]):
                s += value[q] * x[source[q]]
        for j in range(max(0, i - width + 1), i):
            s -= factor[j, i - j] * b[j]
        b[i] = s * factor[i, 0]
    if width == 6:
        for i in range(n - 5):
            s = b[i + 5]
            if gather:
                for q in range(start[i + 5], start[i + 6]):
                    s += value[q] * x[source[q]]
            s -= factor[i, 5] * b[i]
            s -= factor[i + 1, 4] * b[i + 1]
            s -= factor[i + 2, 3] * b[i + 2]
            s -= factor[i + 3, 2] * b[i + 3]
            s -= factor[i + 4, 1] * b[i + 4]
            b[i + 5] = s * factor[i + 5, 0]
    elif width == 8:
        for i in range(n - 7):
            s = b[i + 7]
            if gather:
                for q in range(start[i + 7], start[i + 8]):
                    s += value[q] * x[source[q]]
            s -= factor[i, 7] * b[i]
            s -= factor[i + 1, 6] * b[i + 1]
            s -= factor[i + 2, 5] * b[i + 2]
            s -= factor[i + 3, 4] * b[i + 3]
            s -= factor[i + 4, 3] * b[i + 4]
            s -= factor[i + 5, 2] * b[i + 5]
            s -= factor[i + 6, 1] * b[i + 6]
            b[i + 7] = s * factor[i + 7, 0]


@njit(cache=True)
def band_back_substitute(factor, b):
    """Solve L^T x = z in place (the second half of :func:`band_solve`): x_j = (z_j -
    sum_k L[j + k, j] x_(j + k)) / L_jj, k ascending; straight-line code for the inner rows of
    a band of width 6 or 8, counted by a loop index that only grows (see
    :func:`band_forward_gather`)."""
    n, width = factor.shape
    last = -1
    if width == 6 or width == 8:
        last = max(n - width, -1)
    for j in range(n - 1, last, -1):
        s = b[j]
        for k in range(1, min(width, n - j)):
            s -= factor[j, k] * b[j + k]
        b[j] = s * factor[j, 0]
    if width == 6:
        for q in range(n - 5):
            j = n - 6 - q
            s = b[j]
            s -= factor[j, 1] * b[j + 1]
            s -= factor[j, 2] * b[j + 2]
            s -= factor[j, 3] * b[j + 3]
            s -= factor[j, 4] * b[j + 4]
            s -= factor[j, 5] * b[j + 5]
            b[j] = s * factor[j, 0]
    elif width == 8:
        for q in range(n - 7):
            j = n - 8 - q
            s = b[j]
            s -= factor[j, 1] * b[j + 1]
            s -= factor[j, 2] * b[j + 2]
            s -= factor[j, 3] * b[j + 3]
            s -= factor[j, 4] * b[j + 4]
            s -= factor[j, 5] * b[j + 5]
            s -= factor[j, 6] * b[j + 6]
            s -= factor[j, 7] * b[j + 7]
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
    """out += scale * A x for symmetric A in lower band rows band[j, k] = A[j + k, j].

    Row by row, in the order a column sweep (out[j + k] += scale A[j + k, j] x_j as j ascends,
    then out[j] += scale sum_k A[j + k, j] x_(j + k)) adds the terms: row i takes scale A[i, j]
    x_j for j = i - width + 1 ... i - 1, then scale (A[i, i] x_i + A[i + 1, i] x_(i + 1) + ...),
    so both forms give the same numbers bit for bit while the row's sum stays in a register.
    The inner rows of a band of width 6 or 8 take straight-line code indexed forward from the
    loop's own index (see :func:`band_forward_gather`): 8.9 -> 3.6 us on the standard band."""
    n, width = band.shape
    head = min(width - 1, n)
    inner = 0
    if width == 6 or width == 8:
        inner = max(n - 2 * (width - 1), 0)
    for i in range(head):
        _band_row_add(band, x, out, scale, i)
    if width == 6:
        for q in range(inner):
            i = q + 5
            s = out[i]
            s += scale * band[q, 5] * x[q]
            s += scale * band[q + 1, 4] * x[q + 1]
            s += scale * band[q + 2, 3] * x[q + 2]
            s += scale * band[q + 3, 2] * x[q + 3]
            s += scale * band[q + 4, 1] * x[q + 4]
            acc = band[i, 0] * x[i]
            acc += band[i, 1] * x[i + 1]
            acc += band[i, 2] * x[i + 2]
            acc += band[i, 3] * x[i + 3]
            acc += band[i, 4] * x[i + 4]
            acc += band[i, 5] * x[i + 5]
            out[i] = s + scale * acc
    elif width == 8:
        for q in range(inner):
            i = q + 7
            s = out[i]
            s += scale * band[q, 7] * x[q]
            s += scale * band[q + 1, 6] * x[q + 1]
            s += scale * band[q + 2, 5] * x[q + 2]
            s += scale * band[q + 3, 4] * x[q + 3]
            s += scale * band[q + 4, 3] * x[q + 4]
            s += scale * band[q + 5, 2] * x[q + 5]
            s += scale * band[q + 6, 1] * x[q + 6]
            acc = band[i, 0] * x[i]
            acc += band[i, 1] * x[i + 1]
            acc += band[i, 2] * x[i + 2]
            acc += band[i, 3] * x[i + 3]
            acc += band[i, 4] * x[i + 4]
            acc += band[i, 5] * x[i + 5]
            acc += band[i, 6] * x[i + 6]
            acc += band[i, 7] * x[i + 7]
            out[i] = s + scale * acc
    for i in range(head + inner, n):
        _band_row_add(band, x, out, scale, i)


@njit(cache=True)
def _band_row_add(band, x, out, scale, i):
    """Row i of :func:`band_symv_add` (any width)."""
    n, width = band.shape
    s = out[i]
    for j in range(max(0, i - width + 1), i):
        s += scale * band[j, i - j] * x[j]
    acc = band[i, 0] * x[i]
    for k in range(1, min(width, n - i)):
        acc += band[i, k] * x[i + k]
    out[i] = s + scale * acc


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


# --- the lateral kernel's passes: products and substitutions bit for bit those above, written
# for its width-7 band (straight-line code, indices that only add to the loop's: Numba checks
# every negative index at run time) and a re-solve of only the rows a change reaches ----------

@njit(cache=True)
def band_rows(band):
    """Row form of ``banded.band_symv_add(band, x, out, 1.0)`` without its zero entries:
    (start, source, value) of the terms row i receives from the rows above it (band[j, i - j],
    j ascending, the order that product scatters them), (own_start, own_source, own_value) of
    its own row's terms (band[i, k], k ascending, summed apart and then added) and rows, the
    rows with any term, so :func:`add_band_rows` adds the same nonzero products in the same
    order."""
    n, width = band.shape
    count = np.zeros(n + 1, np.int64)
    own_count = np.zeros(n + 1, np.int64)
    for j in range(n):
        for k in range(min(width, n - j)):
            if band[j, k] != 0.0:
                own_count[j + 1] += 1
                if k > 0:
                    count[j + k + 1] += 1
    start = np.cumsum(count)
    own_start = np.cumsum(own_count)
    source = np.empty(start[n], np.int64)
    value = np.empty(start[n])
    own_source = np.empty(own_start[n], np.int64)
    own_value = np.empty(own_start[n])
    fill = start[:-1].copy()
    own_fill = own_start[:-1].copy()
    for j in range(n):   # rows in ascending order: each target row's terms arrive j ascending
        for k in range(min(width, n - j)):
            entry = band[j, k]
            if entry != 0.0:
                own_source[own_fill[j]] = j + k
                own_value[own_fill[j]] = entry
                own_fill[j] += 1
                if k > 0:
                    source[fill[j + k]] = j
                    value[fill[j + k]] = entry
                    fill[j + k] += 1
    rows = np.flatnonzero((start[1:] > start[:-1]) | (own_start[1:] > own_start[:-1]))
    return start, source, value, own_start, own_source, own_value, rows


@njit(cache=True)
def mass_product(diagonals, x, out):
    """out = M x, bit for bit as ``out[:] = 0; band_symv_add(M, x, out, 1.0)`` gives it, from
    M's diagonals (diagonals[k, j] = M[j + k, j]): row i adds the terms of the rows above it
    (j ascending, as that product scatters them) to +0, then its own row's sum. The rows are
    independent, so a band of width 7 (the two-rail discrete track) takes straight-line code
    whose indices only add to the loop's (Numba checks a negative index at run time, which
    kept the loop from vectorising: 8x slower)."""
    width, n = diagonals.shape
    first = 0
    if width == 7:
        first = max(n - 6, 6)
        for i in range(n - 12):
            s = 0.0
            s += diagonals[6, i] * x[i]
            s += diagonals[5, i + 1] * x[i + 1]
            s += diagonals[4, i + 2] * x[i + 2]
            s += diagonals[3, i + 3] * x[i + 3]
            s += diagonals[2, i + 4] * x[i + 4]
            s += diagonals[1, i + 5] * x[i + 5]
            acc = diagonals[0, i + 6] * x[i + 6]
            acc += diagonals[1, i + 6] * x[i + 7]
            acc += diagonals[2, i + 6] * x[i + 8]
            acc += diagonals[3, i + 6] * x[i + 9]
            acc += diagonals[4, i + 6] * x[i + 10]
            acc += diagonals[5, i + 6] * x[i + 11]
            acc += diagonals[6, i + 6] * x[i + 12]
            out[i + 6] = s + acc
    for i in range(n):
        if 6 <= i < first:
            continue
        s = 0.0
        for j in range(max(0, i - width + 1), i):
            s += diagonals[i - j, j] * x[j]
        acc = diagonals[0, i] * x[i]
        for k in range(1, min(width, n - i)):
            acc += diagonals[k, i] * x[i + k]
        out[i] = s + acc


@njit(cache=True)
def add_band_rows(band_rows_form, x, out):
    """out += A x, bit for bit as ``band_symv_add(A, x, out, 1.0)`` adds it, over the rows of
    A's row form (:func:`band_rows`: its nonzero entries in that product's order; for finite
    values leaving the zero entries out changes no bit, since a sum started at +0 never becomes
    -0 and adding a signed zero to it leaves it as it is). The damping: a few entries per
    support."""
    start, source, value, own_start, own_source, own_value, rows = band_rows_form
    for i in rows:
        s = out[i]
        for q in range(start[i], start[i + 1]):
            s += value[q] * x[source[q]]
        first, last = own_start[i], own_start[i + 1]
        if last > first:
            acc = own_value[first] * x[own_source[first]]
            for q in range(first + 1, last):
                acc += own_value[q] * x[own_source[q]]
            s += acc
        out[i] = s


@njit(cache=True)
def forward_substitute(factor, rhs, forward):
    """forward = L^-1 rhs, band_forward's arithmetic (rhs left as it is); straight-line code with
    indices that only add to the loop's for the inner rows of a band of width 7 (see
    :func:`mass_product`: 1.6x faster than the same loop indexed backwards)."""
    n, width = factor.shape
    first = n
    if width == 7:
        first = min(6, n)
    for i in range(first):
        s = rhs[i]
        for j in range(max(0, i - width + 1), i):
            s -= factor[j, i - j] * forward[j]
        forward[i] = s * factor[i, 0]
    if width == 7:
        for i in range(n - 6):
            s = rhs[i + 6]
            s -= factor[i, 6] * forward[i]
            s -= factor[i + 1, 5] * forward[i + 1]
            s -= factor[i + 2, 4] * forward[i + 2]
            s -= factor[i + 3, 3] * forward[i + 3]
            s -= factor[i + 4, 2] * forward[i + 4]
            s -= factor[i + 5, 1] * forward[i + 5]
            forward[i + 6] = s * factor[i + 6, 0]


@njit(cache=True)
def back_substitute_into(factor, forward, out):
    """out = L^-T forward, band_back_substitute's arithmetic (forward left as it is);
    straight-line code for the inner rows of a band of width 7, as :func:`forward_substitute`."""
    n, width = factor.shape
    last = -1
    if width == 7:
        last = max(n - 7, -1)
    for j in range(n - 1, last, -1):
        s = forward[j]
        for k in range(1, min(width, n - j)):
            s -= factor[j, k] * out[j + k]
        out[j] = s * factor[j, 0]
    if width == 7:
        for q in range(n - 6):
            j = n - 7 - q
            s = forward[j]
            s -= factor[j, 1] * out[j + 1]
            s -= factor[j, 2] * out[j + 2]
            s -= factor[j, 3] * out[j + 3]
            s -= factor[j, 4] * out[j + 4]
            s -= factor[j, 5] * out[j + 5]
            s -= factor[j, 6] * out[j + 6]
            out[j] = s * factor[j, 0]


@njit(cache=True)
def same_bits(a, b):
    """a and b are the same double, bit for bit (NaN never; +0 and -0 told apart)."""
    return a == b and (a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b))


@njit(cache=True)
def local_resolve(factor, rhs, forward, solution, loaded, segments):
    """solution <- (L L^T)^-1 rhs after rhs changed at the DOFs loaded (sorted), in place, where
    forward = L^-1 (rhs before the change) and solution = L^-T forward: bit for bit what
    band_solve(factor, rhs) gives, visiting only the rows the change reaches.

    A row of the forward substitution depends on its right-hand side and the width - 1 rows
    before it, a row of the back substitution on its forward value and the width - 1 rows after
    it. So the forward pass starts at the first loaded DOF and, once width - 1 consecutive rows
    come out bit for bit as before and no loaded DOF is next, every row up to the next loaded
    DOF is unchanged too; the back pass starts at the last row whose forward value changed and
    stops the same way below the changed rows. (The change decays along the band, so it stops
    once it is below the last bit of the old values; where those are exactly zero it runs on
    until the change underflows.) segments (n, 2) is workspace. Returns the rows visited."""
    n, width = factor.shape
    quiet_rows = width - 1
    n_loaded = loaded.size
    n_segments = 0
    visited = 0
    q = 0
    while q < n_loaded:
        i = loaded[q]
        segments[n_segments, 0] = i
        changed = i
        quiet = 0
        while i < n:
            s = rhs[i]
            for j in range(max(0, i - width + 1), i):
                s -= factor[j, i - j] * forward[j]
            value = s * factor[i, 0]
            if same_bits(value, forward[i]):
                quiet += 1
            else:
                quiet = 0
                changed = i
            forward[i] = value
            visited += 1
            while q < n_loaded and loaded[q] <= i:
                q += 1
            i += 1
            if quiet >= quiet_rows and (q >= n_loaded or loaded[q] > i):
                break
        segments[n_segments, 1] = changed
        n_segments += 1
    k = n_segments - 1
    while k >= 0:
        j = segments[k, 1]
        quiet = 0
        while j >= 0:
            s = forward[j]
            for m in range(1, min(width, n - j)):
                s -= factor[j, m] * solution[j + m]
            value = s * factor[j, 0]
            if same_bits(value, solution[j]):
                quiet += 1
            else:
                quiet = 0
            solution[j] = value
            visited += 1
            while k >= 0 and segments[k, 0] >= j:
                k -= 1
            j -= 1
            inside = k >= 0 and segments[k, 1] >= j
            if quiet >= quiet_rows and not inside:
                break
    return visited


# --- the same passes on several right-hand sides at once (the lateral kernel's batch): x (n, R),
# the realisations innermost, so the band's entries are read once for all R and each term is a
# unit-stride loop over the realisations; each column's terms come in the single passes' order,
# so column r is bit for bit what the pass above gives for it alone. One column (R = 1) takes
# the single pass (its straight-line code for a band of width 7) -----------------------------

@njit(cache=True, **NOALIAS)
def mass_product_many(diagonals, x, out):
    """out[:, r] = M x[:, r] for every column r, bit for bit as :func:`mass_product` (a band of
    width 7: its inner rows in straight-line code, a row's sums in registers across the loop over
    the columns)."""
    width, n = diagonals.shape
    n_r = x.shape[1]
    if n_r == 1:
        mass_product(diagonals, x.reshape(n), out.reshape(n))
        return
    first = 0
    if width == 7:
        first = max(n - 6, 6)
        for q in range(n - 12):
            for r in range(n_r):
                s = 0.0
                s += diagonals[6, q] * x[q, r]
                s += diagonals[5, q + 1] * x[q + 1, r]
                s += diagonals[4, q + 2] * x[q + 2, r]
                s += diagonals[3, q + 3] * x[q + 3, r]
                s += diagonals[2, q + 4] * x[q + 4, r]
                s += diagonals[1, q + 5] * x[q + 5, r]
                acc = diagonals[0, q + 6] * x[q + 6, r]
                acc += diagonals[1, q + 6] * x[q + 7, r]
                acc += diagonals[2, q + 6] * x[q + 8, r]
                acc += diagonals[3, q + 6] * x[q + 9, r]
                acc += diagonals[4, q + 6] * x[q + 10, r]
                acc += diagonals[5, q + 6] * x[q + 11, r]
                acc += diagonals[6, q + 6] * x[q + 12, r]
                out[q + 6, r] = s + acc
    acc_row = np.empty(n_r)
    for i in range(n):
        if 6 <= i < first:
            continue
        for r in range(n_r):
            out[i, r] = 0.0
        for j in range(max(0, i - width + 1), i):
            c = diagonals[i - j, j]
            for r in range(n_r):
                out[i, r] += c * x[j, r]
        c = diagonals[0, i]
        for r in range(n_r):
            acc_row[r] = c * x[i, r]
        for k in range(1, min(width, n - i)):
            c = diagonals[k, i]
            for r in range(n_r):
                acc_row[r] += c * x[i + k, r]
        for r in range(n_r):
            out[i, r] += acc_row[r]


@njit(cache=True, **NOALIAS)
def add_band_rows_many(band_rows_form, x, out):
    """out[:, r] += A x[:, r] for every column r, bit for bit as :func:`add_band_rows`."""
    n, n_r = x.shape
    if n_r == 1:
        add_band_rows(band_rows_form, x.reshape(n), out.reshape(n))
        return
    start, source, value, own_start, own_source, own_value, rows = band_rows_form
    acc = np.empty(n_r)
    for i in rows:
        for q in range(start[i], start[i + 1]):
            c, j = value[q], source[q]
            for r in range(n_r):
                out[i, r] += c * x[j, r]
        first, last = own_start[i], own_start[i + 1]
        if last > first:
            c, j = own_value[first], own_source[first]
            for r in range(n_r):
                acc[r] = c * x[j, r]
            for q in range(first + 1, last):
                c, j = own_value[q], own_source[q]
                for r in range(n_r):
                    acc[r] += c * x[j, r]
            for r in range(n_r):
                out[i, r] += acc[r]


@njit(cache=True, **NOALIAS)
def forward_substitute_many(factor, rhs, forward):
    """forward[:, r] = L^-1 rhs[:, r] for every column r, bit for bit as
    :func:`forward_substitute` (rhs left as it is; a band of width 7 as :func:`mass_product_many`)."""
    n, width = factor.shape
    n_r = rhs.shape[1]
    if n_r == 1:
        forward_substitute(factor, rhs.reshape(n), forward.reshape(n))
        return
    first = min(6, n) if width == 7 else n
    for i in range(first):
        for r in range(n_r):
            forward[i, r] = rhs[i, r]
        for j in range(max(0, i - width + 1), i):
            c = factor[j, i - j]
            for r in range(n_r):
                forward[i, r] -= c * forward[j, r]
        c = factor[i, 0]
        for r in range(n_r):
            forward[i, r] *= c
    if width == 7:
        for q in range(n - 6):
            for r in range(n_r):
                s = rhs[q + 6, r]
                s -= factor[q, 6] * forward[q, r]
                s -= factor[q + 1, 5] * forward[q + 1, r]
                s -= factor[q + 2, 4] * forward[q + 2, r]
                s -= factor[q + 3, 3] * forward[q + 3, r]
                s -= factor[q + 4, 2] * forward[q + 4, r]
                s -= factor[q + 5, 1] * forward[q + 5, r]
                forward[q + 6, r] = s * factor[q + 6, 0]


@njit(cache=True, **NOALIAS)
def back_substitute_many(factor, forward, out):
    """out[:, r] = L^-T forward[:, r] for every column r, bit for bit as
    :func:`back_substitute_into` (forward left as it is; a band of width 7 as
    :func:`mass_product_many`)."""
    n, width = factor.shape
    n_r = forward.shape[1]
    if n_r == 1:
        back_substitute_into(factor, forward.reshape(n), out.reshape(n))
        return
    last = max(n - 7, -1) if width == 7 else -1
    for j in range(n - 1, last, -1):
        for r in range(n_r):
            out[j, r] = forward[j, r]
        for k in range(1, min(width, n - j)):
            c = factor[j, k]
            for r in range(n_r):
                out[j, r] -= c * out[j + k, r]
        c = factor[j, 0]
        for r in range(n_r):
            out[j, r] *= c
    if width == 7:
        for q in range(n - 6):
            j = n - 7 - q
            for r in range(n_r):
                s = forward[j, r]
                s -= factor[j, 1] * out[j + 1, r]
                s -= factor[j, 2] * out[j + 2, r]
                s -= factor[j, 3] * out[j + 3, r]
                s -= factor[j, 4] * out[j + 4, r]
                s -= factor[j, 5] * out[j + 5, r]
                s -= factor[j, 6] * out[j + 6, r]
                out[j, r] = s * factor[j, 0]


@njit(cache=True)
def _same_row(a, b, i):
    """Row i of a and b is the same in every column, bit for bit (:func:`same_bits`)."""
    for r in range(a.shape[1]):
        if not same_bits(a[i, r], b[r]):
            return False
    return True


@njit(cache=True, **NOALIAS)
def local_resolve_many(factor, rhs, forward, solution, loaded, segments):
    """:func:`local_resolve` of every column at once (the same loaded DOFs in each): a pass
    stops where width - 1 consecutive rows come out bit for bit as before in every column, so
    each column visits at least the rows its own re-solve would, and the rows it visits beyond
    them recompute their old values exactly. Bit for bit what band_solve(factor, rhs[:, r]) gives
    for each r. Returns the rows visited (each counting every column)."""
    n, width = factor.shape
    n_r = rhs.shape[1]
    if n_r == 1:
        return local_resolve(factor, rhs.reshape(n), forward.reshape(n), solution.reshape(n), loaded, segments)
    quiet_rows = width - 1
    n_loaded = loaded.size
    n_segments = 0
    visited = 0
    old = np.empty(n_r)
    q = 0
    while q < n_loaded:
        i = loaded[q]
        segments[n_segments, 0] = i
        changed = i
        quiet = 0
        while i < n:
            for r in range(n_r):
                old[r] = forward[i, r]
                forward[i, r] = rhs[i, r]
            for j in range(max(0, i - width + 1), i):
                c = factor[j, i - j]
                for r in range(n_r):
                    forward[i, r] -= c * forward[j, r]
            c = factor[i, 0]
            for r in range(n_r):
                forward[i, r] *= c
            if _same_row(forward, old, i):
                quiet += 1
            else:
                quiet = 0
                changed = i
            visited += 1
            while q < n_loaded and loaded[q] <= i:
                q += 1
            i += 1
            if quiet >= quiet_rows and (q >= n_loaded or loaded[q] > i):
                break
        segments[n_segments, 1] = changed
        n_segments += 1
    k = n_segments - 1
    while k >= 0:
        j = segments[k, 1]
        quiet = 0
        while j >= 0:
            for r in range(n_r):
                old[r] = solution[j, r]
                solution[j, r] = forward[j, r]
            for m in range(1, min(width, n - j)):
                c = factor[j, m]
                for r in range(n_r):
                    solution[j, r] -= c * solution[j + m, r]
            c = factor[j, 0]
            for r in range(n_r):
                solution[j, r] *= c
            if _same_row(solution, old, j):
                quiet += 1
            else:
                quiet = 0
            visited += 1
            while k >= 0 and segments[k, 0] >= j:
                k -= 1
            j -= 1
            inside = k >= 0 and segments[k, 1] >= j
            if quiet >= quiet_rows and not inside:
                break
    return visited
