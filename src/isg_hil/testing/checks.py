"""Small analyses over the decoded bus view that acceptance tests share."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isg_hil.config import read_toml
from isg_hil.testing.busview import BusView


class Requirements(dict):
    """`harness/requirements.toml`: the limits of each requirement, `req["soc"]["min_pct"]`."""

    @classmethod
    def load(cls, path: Path) -> "Requirements":
        return cls(read_toml(Path(path), ValueError, "no such requirements file"))


def value_at(view: BusView, signal: str, times: np.ndarray) -> np.ndarray:
    """The latest valid value of `signal` at each of `times` (NaN before its first frame)."""
    t, v = view.series(signal, t_to=times.max() if times.size else -np.inf)     # read no further than needed
    idx = np.searchsorted(t, times, side="right") - 1
    out = np.where(idx >= 0, v[np.clip(idx, 0, None)] if v.size else np.nan, np.nan)
    return out.astype(float)


def envelope(view: BusView, signal: str, times: np.ndarray, age_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of `signal` over the window [t - age_s, t] before each of `times`, the latest
    value before the window included (the value that was in force at its start)."""
    t, v = view.series(signal, t_to=times.max() if times.size else -np.inf)
    lo, hi = np.full(times.shape, np.nan), np.full(times.shape, np.nan)
    if not v.size:
        return lo, hi
    first = np.clip(np.searchsorted(t, times - age_s, side="right") - 1, 0, None)
    last = np.searchsorted(t, times, side="right")
    for i, (a, b) in enumerate(zip(first, last)):
        if b > a:
            lo[i], hi[i] = v[a:b].min(), v[a:b].max()
    return lo, hi


def first_time(times: np.ndarray, mask: np.ndarray, after: float = -np.inf) -> float | None:
    """The first of `times` after `after` where `mask` holds, or None."""
    hit = np.nonzero(mask & (times > after))[0]
    return float(times[hit[0]]) if hit.size else None
