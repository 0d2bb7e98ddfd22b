"""The recursion of the second-order sections that :mod:`railsweep.kernels.filters` designs:
along a history's rows, every column at once (Numba, cached).

Its own module so that importing the filters (and what imports them: the lateral summaries,
the store's layout, ``railsweep status``) loads no Numba; the filters import it when they
filter.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def cascade(sections, values, states):
    """Filter ``values`` (rows, columns) in place along the rows through ``sections``
    (section, 6: b0, b1, b2, 1, a1, a2) in transposed direct form II, y = b0 x + z0,
    z0 = b1 x - a1 y + z1, z1 = b2 x - a2 y, from and updating ``states`` (section, 2,
    columns)."""
    n_rows, n_columns = values.shape
    for i in range(n_rows):
        for s in range(sections.shape[0]):
            b0, b1, b2 = sections[s, 0], sections[s, 1], sections[s, 2]
            a1, a2 = sections[s, 4], sections[s, 5]
            for j in range(n_columns):
                x = values[i, j]
                y = b0 * x + states[s, 0, j]
                states[s, 0, j] = b1 * x - a1 * y + states[s, 1, j]
                states[s, 1, j] = b2 * x - a2 * y
                values[i, j] = y
