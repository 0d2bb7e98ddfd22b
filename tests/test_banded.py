"""Banded linear algebra: the row-form substitutions against the column sweep they replace
(bit for bit) and against a dense solve (round-off)."""

import numpy as np
import pytest

from railsweep.kernels.banded import (band_back_substitute, band_factor, band_forward,
                                      band_forward_gather, band_solve, band_symv_add,
                                      coo_symv_add, diagonal_pattern, diagonal_rows_symv_add,
                                      diagonal_symv_add, empty_diagonals, pattern_symv_add,
                                      row_gather)


def _spd_band(n, width, seed):
    """A random symmetric positive definite banded matrix (dense) and its lower band rows."""
    rng = np.random.default_rng(seed)
    dense = np.zeros((n, n))
    for k in range(1, min(width, n)):
        values = rng.uniform(-1.0, 1.0, n - k)
        dense += np.diag(values, k) + np.diag(values, -k)
    dense += np.diag(np.abs(dense).sum(axis=1) + rng.uniform(0.5, 1.5, n))
    band = np.zeros((n, width))
    for k in range(min(width, n)):
        band[: n - k, k] = np.diagonal(dense, -k)
    return dense, band


def _column_sweep_solve(factor, b):
    """band_solve as it was written before the row form: the forward substitution as a column
    sweep (b[j + k] -= L[j + k, j] z_j), then the back substitution."""
    n, width = factor.shape
    b = b.copy()
    for j in range(n):
        x = b[j] * factor[j, 0]
        b[j] = x
        for k in range(1, min(width, n - j)):
            b[j + k] -= factor[j, k] * x
    for j in range(n - 1, -1, -1):
        s = b[j]
        for k in range(1, min(width, n - j)):
            s -= factor[j, k] * b[j + k]
        b[j] = s * factor[j, 0]
    return b


@pytest.mark.parametrize("n, width", [(1, 1), (4, 6), (5, 6), (6, 6), (7, 6), (6, 8), (7, 8),
                                      (8, 8), (9, 8), (40, 3), (300, 6), (300, 8), (300, 9)])
def test_band_solve__rows_equal_the_column_sweep_bit_for_bit_and_solve_the_system(n, width):
    dense, band = _spd_band(n, width, seed=n + width)
    factor, ok = band_factor(band)
    assert ok
    rhs = np.random.default_rng(7).standard_normal(n)
    x = rhs.copy()
    band_solve(factor, x)
    np.testing.assert_array_equal(x, _column_sweep_solve(factor, rhs))
    np.testing.assert_allclose(x, np.linalg.solve(dense, rhs), rtol=1e-12, atol=1e-12)
    halves = rhs.copy()
    band_forward(factor, halves)
    band_back_substitute(factor, halves)
    np.testing.assert_array_equal(halves, x)


@pytest.mark.parametrize("width", [3, 6, 8, 9])
def test_band_forward_gather__is_the_coo_product_then_the_forward_sweep(width):
    """The damping rows added inside the forward pass: the same numbers as the COO product
    (coo_symv_add, entry order) followed by the forward substitution."""
    n = 200
    _, band = _spd_band(n, width, seed=width)
    factor, ok = band_factor(band)
    assert ok
    rng = np.random.default_rng(3)
    # a symmetric sparse matrix inside the band, lower triangle, entries in a shuffled order
    pairs = [(i, j) for i in range(n) for j in range(max(0, i - width + 1), i + 1)
             if rng.random() < 0.3]
    order = rng.permutation(len(pairs))
    rows = np.array([pairs[q][0] for q in order], np.int64)
    cols = np.array([pairs[q][1] for q in order], np.int64)
    values = rng.uniform(-2.0, 2.0, rows.size)
    source_vector = rng.standard_normal(n)
    rhs = rng.standard_normal(n)

    expected = rhs.copy()
    coo_symv_add(rows, cols, values, source_vector, expected)
    band_forward(factor, expected)
    start, source, value = row_gather(rows, cols, values, n)
    assert start[-1] == 2 * rows.size - np.count_nonzero(rows == cols)
    fused = rhs.copy()
    band_forward_gather(factor, fused, start, source, value, source_vector)
    np.testing.assert_array_equal(fused, expected)


@pytest.mark.parametrize("n, width", [(1, 1), (4, 6), (6, 8), (7, 8), (40, 3), (300, 6),
                                      (300, 8), (300, 9)])
@pytest.mark.parametrize("empty_second", [False, True])
def test_diagonal_rows_symv_add__equals_the_diagonal_passes_bit_for_bit(n, width, empty_second):
    """The row form of the off-diagonal product gives the numbers of diagonal_symv_add (after
    its main diagonal) and of pattern_symv_add bit for bit, with sparse and empty diagonals (a
    track's mass matrix has both), and the product of the dense matrix to round-off."""
    rng = np.random.default_rng(n + 10 * width)
    diagonals = np.zeros((width, n))
    for k in range(min(width, n)):
        # full, sparse and empty diagonals; diagonal 2 full or empty (as the two-rail
        # track's mass)
        fill = rng.random(n - k) < (1.0 if k < 2 or (k == 2 and not empty_second)
                                    else 0.0 if k % 3 == 0 or k == 2 else 0.2)
        diagonals[k, : n - k] = np.where(fill, rng.uniform(-1.0, 1.0, n - k), 0.0)
    x = rng.standard_normal(n)
    start = rng.standard_normal(n)
    main = start + diagonals[0] * x            # the main diagonal, as the kernels add it first

    empty = empty_diagonals(diagonals)
    np.testing.assert_array_equal(empty, ~diagonals.any(axis=1))
    rows = main.copy()
    diagonal_rows_symv_add(diagonals, empty, x, rows)
    passes = start.copy()
    diagonal_symv_add(diagonals, x, passes, 1.0)
    np.testing.assert_array_equal(rows, passes)
    pattern = main.copy()
    pattern_symv_add(diagonals, *diagonal_pattern(diagonals), x, pattern)
    np.testing.assert_array_equal(rows, pattern)
    dense = np.diag(diagonals[0])
    for k in range(1, min(width, n)):
        dense += np.diag(diagonals[k, : n - k], -k) + np.diag(diagonals[k, : n - k], k)
    np.testing.assert_allclose(rows, start + dense @ x, rtol=1e-12, atol=1e-12)


def _column_sweep_symv_add(band, x, out, scale):
    """band_symv_add as it was written before the row form: a column sweep."""
    n, width = band.shape
    out = out.copy()
    for j in range(n):
        acc = band[j, 0] * x[j]
        for k in range(1, min(width, n - j)):
            out[j + k] += scale * band[j, k] * x[j]
            acc += band[j, k] * x[j + k]
        out[j] += scale * acc
    return out


@pytest.mark.parametrize("n, width", [(1, 1), (3, 6), (9, 6), (10, 6), (11, 6), (12, 6),
                                      (13, 8), (14, 8), (15, 8), (300, 6), (300, 8), (300, 9),
                                      (40, 3)])
def test_band_symv_add__rows_equal_the_column_sweep_bit_for_bit(n, width):
    dense, band = _spd_band(n, width, seed=2 * n + width)
    rng = np.random.default_rng(n)
    x, out = rng.standard_normal(n), rng.standard_normal(n)
    expected = _column_sweep_symv_add(band, x, out, -0.1)
    got = out.copy()
    band_symv_add(band, x, got, -0.1)
    np.testing.assert_array_equal(got.view(np.int64), expected.view(np.int64))
    np.testing.assert_allclose(got, out - 0.1 * dense @ x, rtol=1e-12, atol=1e-12)
