"""Calibration maps: 1-D curves and 2-D tables with linear interpolation, clamped at the ends.

They are called at every controller cycle with scalars, so they avoid numpy's per-call overhead
(numpy.interp on a scalar costs about 2 us; `bisect` plus one multiply costs a fraction).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence


class Curve:
    """y(x), piecewise linear through the breakpoints, constant beyond the ends."""

    __slots__ = ("xs", "ys", "_slopes")

    def __init__(self, xs: Sequence[float], ys: Sequence[float]):
        if len(xs) != len(ys) or len(xs) < 2:
            raise ValueError("a curve needs at least two (x, y) breakpoints of equal count")
        self.xs = [float(x) for x in xs]
        self.ys = [float(y) for y in ys]
        self._slopes = [(y1 - y0) / (x1 - x0) for x0, x1, y0, y1 in zip(self.xs, self.xs[1:], self.ys, self.ys[1:])]

    def __call__(self, x: float) -> float:
        xs = self.xs
        if x <= xs[0]:
            return self.ys[0]
        if x >= xs[-1]:
            return self.ys[-1]
        i = bisect_right(xs, x) - 1
        return self.ys[i] + self._slopes[i] * (x - xs[i])

    def scaled(self, x_factor: float = 1.0, y_factor: float = 1.0) -> "Curve":
        return Curve([x * x_factor for x in self.xs], [y * y_factor for y in self.ys])


class Table2D:
    """z(x, y) bilinear on a grid: `rows[i][j]` is z at (x = xs[j], y = ys[i])."""

    __slots__ = ("xs", "ys", "rows")

    def __init__(self, xs: Sequence[float], ys: Sequence[float], rows: Sequence[Sequence[float]]):
        self.xs = [float(x) for x in xs]
        self.ys = [float(y) for y in ys]
        self.rows = [Curve(self.xs, row) for row in rows]

    def __call__(self, x: float, y: float) -> float:
        ys = self.ys
        if y <= ys[0]:
            return self.rows[0](x)
        if y >= ys[-1]:
            return self.rows[-1](x)
        i = bisect_right(ys, y) - 1
        w = (y - ys[i]) / (ys[i + 1] - ys[i])
        return (1.0 - w) * self.rows[i](x) + w * self.rows[i + 1](x)


RPM = 3.141592653589793 / 30.0   # rad/s per rpm
