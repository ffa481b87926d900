"""Percentiles of a stream in bounded memory: a loop that runs for hours must not keep every sample.

Samples (seconds, >= 0) go into a ring buffer, appended in O(1); when it is full, its oldest
`FOLD` samples are folded into a histogram with numpy in one call (a fold of the whole buffer, 50,000
samples, stalled a real-time loop for 3 ms, at the same count of samples in every run; one of `FOLD`
costs tens of microseconds, and nothing is moved in memory). The bins are log-spaced, `BINS_PER_DECADE` per decade from 10 ns
to 100 s (a percentile is exact to the bin: 2 % of its value), with the exact count and maximum
kept apart. `recent(n)` gives the last samples still in the buffer (the dashboard's last second).
"""

from __future__ import annotations

import numpy as np

LOW_S, HIGH_S = 1e-8, 1e2
BINS_PER_DECADE = 120
EDGES = np.logspace(np.log10(LOW_S), np.log10(HIGH_S), int(np.log10(HIGH_S / LOW_S)) * BINS_PER_DECADE + 1)
CENTRES = np.concatenate([[0.0], np.sqrt(EDGES[:-1] * EDGES[1:]), [HIGH_S]])   # below LOW_S, bins, above


FOLD = 1024


class StreamQuantiles:
    def __init__(self, buffer: int = 1 << 16, keep_recent: int = 1 << 14):
        self._buffer = np.empty(buffer)
        self._start = 0                   # the oldest buffered sample's index in the ring
        self._n = 0                       # samples in the buffer
        self.keep_recent = min(keep_recent, buffer // 2)
        self._fold_size = max(1, min(FOLD, buffer - self.keep_recent))
        self._hist = np.zeros(len(CENTRES), dtype=np.int64)
        self.count = 0
        self.max = 0.0

    def add(self, value: float) -> None:
        size = len(self._buffer)
        if self._n == size:
            self._fold(self._fold_size)
        self._buffer[(self._start + self._n) % size] = value
        self._n += 1
        self.count += 1
        if value > self.max:
            self.max = value

    def _fold(self, n: int) -> None:
        """Move up to the oldest `n` buffered samples into the histogram; a fold stops at the ring's
        end, the next one starts at its beginning."""
        n = min(n, self._n, len(self._buffer) - self._start)
        chunk = self._buffer[self._start:self._start + n]
        self._hist += np.bincount(np.searchsorted(EDGES, chunk, side="right"), minlength=len(CENTRES))
        self._start = (self._start + n) % len(self._buffer)
        self._n -= n

    def _buffered(self) -> np.ndarray:
        """The buffered samples, oldest first."""
        end = self._start + self._n
        if end <= len(self._buffer):
            return self._buffer[self._start:end]
        return np.concatenate([self._buffer[self._start:], self._buffer[:end - len(self._buffer)]])

    def recent(self, n: int) -> np.ndarray:
        """The last `n` samples, as far as the buffer still holds them."""
        buffered = self._buffered()
        return buffered[max(0, buffered.size - n):]

    def percentiles(self, qs) -> list[float]:
        """Percentiles (0-100) of every sample so far; exact while all samples are still buffered."""
        if self.count == 0:
            return [0.0 for _ in qs]
        buffered = self._buffered()
        if self.count == self._n:
            return [float(v) for v in np.percentile(buffered, qs)]
        hist = self._hist + np.bincount(np.searchsorted(EDGES, buffered, side="right"),
                                        minlength=len(CENTRES))
        cumulative = np.cumsum(hist)
        out = []
        for q in qs:
            i = int(np.searchsorted(cumulative, q / 100.0 * (self.count - 1), side="right"))
            out.append(min(float(CENTRES[i]), self.max))
        return out
