"""Compiled twins of `isg_hil.maps`: linear interpolation clamped at the ends, on the padded
breakpoint arrays of a parameter record (`layout.PARAMS`). Same arithmetic in the same order as
`Curve` and `Table2D`, so both loops get the same numbers."""

from __future__ import annotations

from isg_hil.kernel.compiler import compiled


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
    """`Curve.__call__`: y(x) through n breakpoints, constant beyond the ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = segment(n, xs, x)
    return ys[i] + (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) * (x - xs[i])


@compiled
def pedal_map(p, alpha, omega):
    """Phi(alpha, omega) of figure 5a: `Table2D.__call__` on the pedal map."""
    na, ns, xs, ys = p.pedal_na, p.pedal_ns, p.pedal_alpha, p.pedal_speed
    if omega <= ys[0]:
        return curve(na, xs, p.pedal_phi[0], alpha)
    if omega >= ys[ns - 1]:
        return curve(na, xs, p.pedal_phi[ns - 1], alpha)
    i = segment(ns, ys, omega)
    w = (omega - ys[i]) / (ys[i + 1] - ys[i])
    return (1.0 - w) * curve(na, xs, p.pedal_phi[i], alpha) + w * curve(na, xs, p.pedal_phi[i + 1], alpha)


@compiled
def pedal_map_inverse(p, fraction, omega):
    """alpha with Phi(alpha, omega) = fraction (`DriverKnowledge.pedal_travel` with the learned map)."""
    na, ns, alphas, ys = p.pedal_na, p.pedal_ns, p.pedal_alpha, p.pedal_speed
    if omega <= ys[0]:
        i, w = 0, 0.0
    elif omega >= ys[ns - 1]:
        i, w = ns - 2, 1.0
    else:
        i = segment(ns, ys, omega)
        if ys[i] == omega:        # bisect_left lands one row lower at a breakpoint, with w = 1
            i -= 1
        w = (omega - ys[i]) / (ys[i + 1] - ys[i])
    lo_row, hi_row = p.pedal_phi[i], p.pedal_phi[i + 1]
    first = (1.0 - w) * lo_row[0] + w * hi_row[0]
    if fraction <= first:
        return alphas[0]
    if fraction >= (1.0 - w) * lo_row[na - 1] + w * hi_row[na - 1]:
        return alphas[na - 1]
    previous = first
    for j in range(1, na):
        phi = (1.0 - w) * lo_row[j] + w * hi_row[j]
        if phi >= fraction:
            return alphas[j - 1] + (alphas[j] - alphas[j - 1]) * (fraction - previous) / (phi - previous)
        previous = phi
    return alphas[na - 1]
