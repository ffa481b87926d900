"""Percentiles of a stream in bounded memory: a loop that runs for hours must not keep every sample.

Samples (seconds, >= 0) go into a small buffer, appended in O(1); a full buffer is folded into a
histogram with numpy in one call. The bins are log-spaced, `BINS_PER_DECADE` per decade from 10 ns
to 100 s (a percentile is exact to the bin: 2 % of its value), with the exact count and maximum
kept apart. `recent(n)` gives the last samples still in the buffer (the dashboard's last second).
"""

from __future__ import annotations

import numpy as np

LOW_S, HIGH_S = 1e-8, 1e2
BINS_PER_DECADE = 120
EDGES = np.logspace(np.log10(LOW_S), np.log10(HIGH_S), int(np.log10(HIGH_S / LOW_S)) * BINS_PER_DECADE + 1)
CENTRES = np.concatenate([[0.0], np.sqrt(EDGES[:-1] * EDGES[1:]), [HIGH_S]])   # below LOW_S, bins, above


class StreamQuantiles:
    def __init__(self, buffer: int = 1 << 16, keep_recent: int = 1 << 14):
        self._buffer = np.empty(buffer)
        self._n = 0                       # samples in the buffer
        self.keep_recent = min(keep_recent, buffer // 2)
        self._hist = np.zeros(len(CENTRES), dtype=np.int64)
        self.count = 0
        self.max = 0.0

    def add(self, value: float) -> None:
        if self._n == len(self._buffer):
            self._fold(self._n - self.keep_recent)
        self._buffer[self._n] = value
        self._n += 1
        self.count += 1
        if value > self.max:
            self.max = value

    def _fold(self, n: int) -> None:
        """Move the oldest `n` buffered samples into the histogram."""
        if n <= 0:
            return
        self._hist += np.bincount(np.searchsorted(EDGES, self._buffer[:n], side="right"), minlength=len(CENTRES))
        self._buffer[:self._n - n] = self._buffer[n:self._n]
        self._n -= n

    def recent(self, n: int) -> np.ndarray:
        """The last `n` samples, as far as the buffer still holds them."""
        return self._buffer[max(0, self._n - n):self._n]

    def percentiles(self, qs) -> list[float]:
        """Percentiles (0-100) of every sample so far; exact while all samples are still buffered."""
        if self.count == 0:
            return [0.0 for _ in qs]
        if self.count == self._n:
            return [float(v) for v in np.percentile(self._buffer[:self._n], qs)]
        hist = self._hist + np.bincount(np.searchsorted(EDGES, self._buffer[:self._n], side="right"),
                                        minlength=len(CENTRES))
        cumulative = np.cumsum(hist)
        out = []
        for q in qs:
            i = int(np.searchsorted(cumulative, q / 100.0 * (self.count - 1), side="right"))
            out.append(min(float(CENTRES[i]), self.max))
        return out
