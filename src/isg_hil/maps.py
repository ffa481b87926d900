"""Calibration maps: linear interpolation through breakpoints, clamped at the ends.

A curve is (n, xs, ys) in a parameter record: n breakpoints at the front of fixed-size arrays
(`records`). A 2-D table is rows of curves over a second axis, blended linearly between rows.
"""

from __future__ import annotations

from isg_hil.jit import compiled


@compiled
def segment(n, xs, x):
    """i with xs[i] <= x < xs[i + 1], for xs[0] < x < xs[n - 1] (what bisect_right(xs, x) - 1 gives)."""
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@compiled
def curve(n, xs, ys, x):
    """y(x) through n breakpoints, constant beyond the ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = segment(n, xs, x)
    return ys[i] + (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) * (x - xs[i])


@compiled
def table(nx, xs, ny, ys, rows, x, y):
    """z(x, y) on a grid, `rows[i]` the curve z(x) at y = ys[i]: linear in x, blended linearly in y."""
    if y <= ys[0]:
        return curve(nx, xs, rows[0], x)
    if y >= ys[ny - 1]:
        return curve(nx, xs, rows[ny - 1], x)
    i = segment(ny, ys, y)
    w = (y - ys[i]) / (ys[i + 1] - ys[i])
    return (1.0 - w) * curve(nx, xs, rows[i], x) + w * curve(nx, xs, rows[i + 1], x)


@compiled
def table_inverse(nx, xs, ny, ys, rows, z, y):
    """x with table(x, y) = z, for rows that do not decrease in x; clamped to [xs[0], xs[nx - 1]]."""
    if y <= ys[0]:
        i, w = 0, 0.0
    elif y >= ys[ny - 1]:
        i, w = ny - 2, 1.0
    else:
        i = segment(ny, ys, y)
        if ys[i] == y:            # at a breakpoint: the lower row pair, with w = 1
            i -= 1
        w = (y - ys[i]) / (ys[i + 1] - ys[i])
    lo_row, hi_row = rows[i], rows[i + 1]
    first = (1.0 - w) * lo_row[0] + w * hi_row[0]
    if z <= first:
        return xs[0]
    if z >= (1.0 - w) * lo_row[nx - 1] + w * hi_row[nx - 1]:
        return xs[nx - 1]
    previous = first
    for j in range(1, nx):
        value = (1.0 - w) * lo_row[j] + w * hi_row[j]
        if value >= z:
            return xs[j - 1] + (xs[j] - xs[j - 1]) * (z - previous) / (value - previous)
        previous = value
    return xs[nx - 1]
