"""A drive cycle: target speed, the driver's gear selection and the clutch-disengaged periods.

A cycle is composed of segment tables (`data/<name>.csv`): within a segment the speed changes
linearly. The gear column (`docs/cycles.md`): ``n`` = gear n with the clutch engaged, ``PM`` =
neutral with the clutch engaged, ``Kn`` = gear n selected with the clutch disengaged, ``GC`` = a
gear change with the clutch disengaged (the next gear is being selected). The NEDC's schedule is
UNECE R83 Annex 4a; the WLTC's and the US cycles' come from the GTR 15 gearshift calculation for
this car (`tools/cycles/make_cycles.py`, which wrote those tables). Each cycle carries the speed
tolerance of its regulation; the time tolerance is +-1 s for all of them.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, replace
from importlib import resources

import numpy as np

from isg_hil.errors import UserError

KMH_PER_MPH = 1.609344


@dataclass(frozen=True)
class CycleSpec:
    tables: list[str]
    tolerance_kmh: float       # the speed tolerance of the band (the time tolerance is +-1 s)
    regulation: str


R83 = CycleSpec([], 2.0, "UNECE R83 / R101: +-2 km/h, +-1 s")
GTR15 = CycleSpec([], 2.0, "GTR 15 / Regulation (EU) 2017/1151: +-2 km/h, +-1 s")
EPA = CycleSpec([], 2.0 * KMH_PER_MPH, "40 CFR 86.115: +-2 mph, +-1 s")

CYCLES: dict[str, CycleSpec] = {
    "nedc": replace(R83, tables=["ece15"] * 4 + ["eudc"]),
    "ece15": replace(R83, tables=["ece15"]),
    "eudc": replace(R83, tables=["eudc"]),
    "wltc3b": replace(GTR15, tables=["wltc3b"]),
    "udds": replace(EPA, tables=["udds"]),
    "hwfet": replace(EPA, tables=["hwfet"]),
    "us06": replace(EPA, tables=["us06"]),
}


class CycleError(ValueError, UserError):
    """A cycle name, a segment table or a segment selection is wrong (one-line message)."""


@dataclass(frozen=True)
class Segment:
    duration_s: float
    from_kmh: float
    to_kmh: float
    gear: int            # the gear the driver selects (0 = neutral)
    clutch_open: bool    # the schedule asks for the clutch to be disengaged
    operation: str


@dataclass(frozen=True)
class DriveCycle:
    """A cycle sampled on a fixed grid: ``speed_m_s[k]`` is the target at ``k * dt``."""

    name: str
    dt: float
    speed_m_s: np.ndarray
    gear: np.ndarray
    clutch_open: np.ndarray
    gear_change: np.ndarray   # inside a GC segment (the driver is shifting)
    repeat_length: int        # samples of one repeat (for per-repeat figures)
    tolerance_kmh: float = 2.0    # the regulation's speed tolerance (`CycleSpec`)

    @property
    def duration_s(self) -> float:
        return (len(self.speed_m_s) - 1) * self.dt

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_m_s, dx=self.dt))

    def truncated(self, samples: int) -> "DriveCycle":
        """The first `samples` samples (what a run stopped early has driven)."""
        return replace(self, speed_m_s=self.speed_m_s[:samples], gear=self.gear[:samples],
                       clutch_open=self.clutch_open[:samples], gear_change=self.gear_change[:samples],
                       repeat_length=min(self.repeat_length, samples))


def _read_segments(table: str) -> list[Segment]:
    try:
        text = resources.files("isg_hil.cycles").joinpath("data", f"{table}.csv").read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CycleError(f"cycle table '{table}.csv' not found") from None
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    rows = list(csv.DictReader(io.StringIO("\n".join(lines))))
    return parse_segments([(r["duration_s"], r["from_kmh"], r["to_kmh"], r["gear"], r["operation"]) for r in rows],
                          f"cycle table '{table}.csv'")


def parse_segments(rows, where: str) -> list[Segment]:
    """Segments from rows (duration_s, from_kmh, to_kmh, gear code, operation), as in the CSV tables."""
    segments: list[Segment] = []
    for i, row in enumerate(rows):
        try:
            duration, v0, v1, code, operation = row
            duration, v0, v1 = float(duration), float(v0), float(v1)
            code = str(code).strip().upper()
            if code == "PM":
                gear, clutch_open = 0, False
            elif code == "GC":
                gear, clutch_open = -1, True          # resolved to the next segment's gear below
            elif code.startswith("K"):
                gear, clutch_open = int(code[1:]), True
            else:
                gear, clutch_open = int(code), False
        except (TypeError, ValueError):
            raise CycleError(f"{where}: segment {i + 1} must be [duration_s, from_kmh, to_kmh, gear, operation] "
                             f"with gear n, Kn, PM or GC, got {row!r}") from None
        if duration <= 0 or v0 < 0 or v1 < 0 or not 0 <= gear <= 5 and gear != -1:
            raise CycleError(f"{where}: segment {i + 1} needs duration > 0, speeds >= 0 and gear 0..5, got {row!r}")
        segments.append(Segment(duration, v0, v1, gear, clutch_open, str(operation).strip()))
    if not segments:
        raise CycleError(f"{where}: no segments")
    for i, seg in enumerate(segments):
        if seg.gear == -1:
            nxt = next((s.gear for s in segments[i + 1:] if s.gear > 0), 0)
            segments[i] = Segment(seg.duration_s, seg.from_kmh, seg.to_kmh, nxt, True, seg.operation)
    return segments


def load_cycle(name: str = "nedc", dt: float = 0.01, repeat: int = 1,
               t_from: float | None = None, t_to: float | None = None) -> DriveCycle:
    """Sample cycle `name` every `dt` seconds, cut to [t_from, t_to] and repeated `repeat` times."""
    if name not in CYCLES:
        raise CycleError(f"unknown cycle '{name}' (known: {', '.join(sorted(CYCLES))})")
    spec = CYCLES[name]
    segments = [seg for table in spec.tables for seg in _read_segments(table)]
    return replace(sample_segments(name, segments, dt, repeat, t_from, t_to), tolerance_kmh=spec.tolerance_kmh)


def sample_segments(name: str, segments: list[Segment], dt: float = 0.01, repeat: int = 1,
                    t_from: float | None = None, t_to: float | None = None) -> DriveCycle:
    """Sample `segments` every `dt` seconds, cut to [t_from, t_to] and repeated `repeat` times."""
    if repeat < 1:
        raise CycleError(f"--repeat must be at least 1, got {repeat}")
    total = sum(s.duration_s for s in segments)
    start = 0.0 if t_from is None else float(t_from)
    stop = total if t_to is None else float(t_to)
    if not 0.0 <= start < stop <= total:
        raise CycleError(f"segment selection --from {start:g} --to {stop:g} must satisfy 0 <= from < to <= {total:g} s")

    n = int(round(total / dt)) + 1
    t = np.arange(n) * dt
    edges = np.cumsum([0.0] + [s.duration_s for s in segments])
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(segments) - 1)
    seg_from = np.array([s.from_kmh for s in segments])[idx]
    seg_to = np.array([s.to_kmh for s in segments])[idx]
    seg_len = np.array([s.duration_s for s in segments])[idx]
    frac = np.clip((t - edges[idx]) / seg_len, 0.0, 1.0)
    speed = (seg_from + (seg_to - seg_from) * frac) / 3.6
    gear = np.array([s.gear for s in segments], dtype=np.int8)[idx]
    clutch_open = np.array([s.clutch_open for s in segments], dtype=bool)[idx]
    gear_change = np.array([s.operation == "gear change" for s in segments], dtype=bool)[idx]

    k0, k1 = int(round(start / dt)), int(round(stop / dt))
    one = slice(k0, k1 + 1)
    arrays = [a[one] for a in (speed, gear, clutch_open, gear_change)]
    if repeat > 1:
        # each repeat shares its first sample with the previous repeat's last one
        arrays = [np.concatenate([a] + [a[1:]] * (repeat - 1)) for a in arrays]
    return DriveCycle(name, dt, *arrays, repeat_length=k1 - k0)
