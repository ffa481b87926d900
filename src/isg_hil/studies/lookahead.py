"""The look-ahead study: the paper's two open questions (section 5), answered on five cycles.

    (1) the best look-ahead time t_ad of eq. 34;  (2) whether a multi-step look-ahead does better.

`run_study` drives the grid cycles x t_ad x N (`driver.lookahead.steps`) x regeneration modes on
the compiled sweep (`sweeps.sweep`, the closed loop every run uses), one row per point with the
figures of a sweep row plus the cycle's duration, switches per minute and the share of time
outside the regulation's band. `best_choices` names the best (t_ad, N) per cycle and regeneration
mode by the criterion below, and one robust choice over all cycles.

Criterion (per cycle and regeneration mode), stated so that it can be argued with:
  1. admissible: time outside the band <= 2 % of the cycle (the drive would count) and pedal
     switches <= 5 per minute (a driver who does not pump the pedals);
  2. among the admissible points, the best tracking (speed error RMS) r*; every admissible point
     within 5 % of r* is as good;
  3. of those, the smallest t_ad, then the smallest N: the least anticipation that does the job.
  If no point is admissible on the switches, step 1 keeps the points within the band and step 2
  takes the fewest switches instead of the RMS (and the row says "switches not reached").
Robust choice: among the (t_ad, N) within the band on every cycle, the one that is at most 5
switches/min on the most cycles, then the one whose worst RMS relative to the cycle's best RMS
(within the band) is smallest: the per-cycle criterion's admissibility first, then its tracking.

`target_switches` is a reference for the switch counts: the pedal switches of a driver who follows
the target exactly, i.e. the changes of the pedal class the target's own acceleration asks for
against the decelerations the car reaches without the brake (eq. 46-48 at the cycle's gear). It
is not a lower bound: within the band a driver may smooth over the target's short wiggles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from isg_hil.errors import UserError

CYCLES = ("nedc", "wltc3b", "udds", "hwfet", "us06")
T_AD = "0.2:3.0:0.1"
STEPS = (1, 2, 3, 5)
REGENS = ("reg3", "off")
MAX_OUTSIDE_SHARE = 0.02
MAX_SWITCHES_PER_MIN = 5.0
RMS_WITHIN = 0.05
T_AD_KEY, STEPS_KEY = "driver.lookahead.lookahead_time_s", "driver.lookahead.steps"


class StudyError(ValueError, UserError):
    """A study option that is wrong (one-line message)."""


def parse_range(text: str) -> list[float]:
    """'FROM:TO:STEP' (inclusive) or 'A,B,C' -> the values of t_ad (s)."""
    try:
        if ":" in text:
            lo, hi, step = (float(x) for x in text.split(":"))
            if step <= 0 or hi < lo:
                raise ValueError
            n = int(round((hi - lo) / step)) + 1
            values = [round(lo + i * step, 6) for i in range(n)]
        else:
            values = [float(x) for x in text.split(",")]
    except ValueError:
        raise StudyError(f"--t-ad {text!r}: expected FROM:TO:STEP with STEP > 0 and TO >= FROM, or a list A,B,C") from None
    if not values or min(values) <= 0:
        raise StudyError(f"--t-ad {text!r}: look-ahead times must be > 0 s")
    return values


def parse_list(text: str, what: str, convert=str) -> list:
    try:
        values = [convert(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError:
        raise StudyError(f"{what} {text!r}: expected a comma-separated list") from None
    if not values:
        raise StudyError(f"{what} {text!r}: empty")
    return values


@dataclass(frozen=True)
class Study:
    cycles: tuple[str, ...] = CYCLES
    t_ad: tuple[float, ...] = tuple(parse_range(T_AD))
    steps: tuple[int, ...] = STEPS
    regens: tuple[str, ...] = REGENS

    @property
    def points(self) -> int:
        return len(self.cycles) * len(self.t_ad) * len(self.steps) * len(self.regens)


def run_study(study: Study, executor=None, ecus=None) -> list[dict]:
    """One row per grid point, cycle by cycle."""
    from isg_hil.cycles import CycleError, load_cycle
    from isg_hil.sweeps import SweepError, sweep

    grid = {"regen": list(study.regens), STEPS_KEY: list(study.steps), T_AD_KEY: list(study.t_ad)}
    rows = []
    for cycle in study.cycles:
        try:
            duration = load_cycle(cycle).duration_s
        except CycleError as exc:
            raise StudyError(str(exc)) from None
        try:
            points = sweep(grid, cycle=cycle, executor=executor, ecus=ecus)
        except SweepError as exc:
            raise StudyError(str(exc)) from None
        for r in points:
            rows.append({"cycle": cycle, "regen": r["regen"], "t_ad_s": r[T_AD_KEY], "steps": int(r[STEPS_KEY]),
                         "duration_s": duration,
                         "outside_tolerance_s": r["outside_tolerance_s"],
                         "outside_pct": 100.0 * r["outside_tolerance_s"] / duration,
                         "speed_rms_kmh": r["speed_rms_kmh"],
                         "pedal_switches": r["pedal_switches"],
                         "switches_per_min": r["pedal_switches"] / (duration / 60.0),
                         "fuel_l_per_100km": r["fuel_l_per_100km"], "regen_kJ": r["regen_kJ"],
                         "soc_end": r["soc_end"], "distance_km": r["distance_km"]})
    return rows


def _choose(rows: list[dict]) -> tuple[dict, str]:
    within = [r for r in rows if r["outside_pct"] <= 100.0 * MAX_OUTSIDE_SHARE]
    if not within:
        return min(rows, key=lambda r: r["outside_pct"]), "band not reached"
    calm = [r for r in within if r["switches_per_min"] <= MAX_SWITCHES_PER_MIN]
    if calm:
        best = min(r["speed_rms_kmh"] for r in calm)
        good = [r for r in calm if r["speed_rms_kmh"] <= (1.0 + RMS_WITHIN) * best]
        return min(good, key=lambda r: (r["t_ad_s"], r["steps"])), "met"
    fewest = min(r["switches_per_min"] for r in within)
    good = [r for r in within if r["switches_per_min"] <= (1.0 + RMS_WITHIN) * fewest]
    return min(good, key=lambda r: (r["speed_rms_kmh"], r["t_ad_s"], r["steps"])), "switches not reached"


def best_choices(rows: list[dict]) -> list[dict]:
    """The chosen point per (cycle, regen) and the robust choice per regen (cycle '*all*')."""
    out = []
    keys = list(dict.fromkeys((r["cycle"], r["regen"]) for r in rows))
    for cycle, regen in keys:
        chosen, verdict = _choose([r for r in rows if r["cycle"] == cycle and r["regen"] == regen])
        paper = [r for r in rows if r["cycle"] == cycle and r["regen"] == regen and r["steps"] == 1
                 and abs(r["t_ad_s"] - 1.0) < 1e-9]
        out.append({**chosen, "criterion": verdict, "paper_t_ad_1s_rms_kmh": paper[0]["speed_rms_kmh"] if paper else None,
                    "paper_t_ad_1s_switches_per_min": paper[0]["switches_per_min"] if paper else None})
    for regen in dict.fromkeys(r["regen"] for r in rows):
        mine = [r for r in rows if r["regen"] == regen and r["outside_pct"] <= 100.0 * MAX_OUTSIDE_SHARE]
        cycles = list(dict.fromkeys(r["cycle"] for r in rows if r["regen"] == regen))
        best_rms = {c: min((r["speed_rms_kmh"] for r in mine if r["cycle"] == c), default=None) for c in cycles}
        scores = {}
        for key in dict.fromkeys((r["t_ad_s"], r["steps"]) for r in mine):
            at = [r for r in mine if (r["t_ad_s"], r["steps"]) == key]
            if len(at) == len(cycles):            # within the band on every cycle
                calm = sum(r["switches_per_min"] <= MAX_SWITCHES_PER_MIN for r in at)
                rms = max(r["speed_rms_kmh"] / best_rms[r["cycle"]] for r in at)
                scores[key] = (-calm, rms, max(r["switches_per_min"] for r in at))
        if scores:
            (t_ad, steps), (calm, rms, switches) = min(scores.items(), key=lambda kv: (kv[1], kv[0]))
            out.append({"cycle": "*all*", "regen": regen, "t_ad_s": t_ad, "steps": steps,
                        "criterion": f"within the band on all {len(cycles)} cycles, <= 5 switches/min on {-calm}; "
                                     f"worst RMS {rms:.2f} x the cycle's best; at most {switches:.2f} switches/min"})
    return out


def target_switches(cycle_name: str, regen: str = "reg3", ecus=None, sample_s: float = 0.1) -> float:
    """Pedal switches per minute of a driver who follows the target exactly (module docstring)."""
    from isg_hil import config
    from isg_hil.cycles import load_cycle
    from isg_hil.driver.knowledge import thresholds
    from isg_hil.options import RunOptions
    from isg_hil.sim import Records

    cycle = load_cycle(cycle_name, 0.01)
    records = Records.of(config.load_calibration(ecus), RunOptions(regen=regen))
    p, s = records.params[0], records.state[0]
    every = int(round(sample_s / cycle.dt))
    v, gear, declutched, shifting = cycle.speed_m_s, cycle.gear, cycle.clutch_open, cycle.gear_change
    classes, last = [], 2
    for k in range(0, len(v) - 1, every):
        if not shifting[k]:
            accel = (v[k + 1] - v[k]) / cycle.dt
            if v[k] <= 0.0 and accel <= 0.0:
                last = 2                                   # standstill: the brake is held
            else:
                v_pass, v1_reg, _ = thresholds(p, s, v[k], 0 if declutched[k] else int(gear[k]))
                last = 0 if accel > v_pass else (1 if accel >= v1_reg else 2)
        classes.append(last)
    return float(np.count_nonzero(np.diff(classes))) / (cycle.duration_s / 60.0)


def write_outputs(rows: list[dict], best: list[dict], references: dict, out: Path) -> list[Path]:
    """lookahead.csv (every point), best.csv (the choices), best.md (the table of docs/results.md)."""
    from isg_hil.sweeps import write_table

    out.mkdir(parents=True, exist_ok=True)
    paths = [write_table(rows, out / "lookahead.csv"), write_table(best, out / "best.csv")]
    table = out / "best.md"
    table.write_text(best_markdown(best, references) + "\n")
    return paths + [table]


def best_markdown(best: list[dict], references: dict) -> str:
    """The choices as a markdown table (best.md; docs/results.md), beside the target's own switches
    (`references[(cycle, regen)]`, `target_switches`) and the paper's t_ad = 1 s, N = 1."""
    lines = ["| cycle | regen | best t_ad (s) | N | RMS (km/h) | outside band (%) | switches/min | target's own switches/min "
             "| t_ad = 1 s, N = 1: RMS, switches/min | criterion |", "|---|---|---|---|---|---|---|---|---|---|"]
    for b in best:
        if b["cycle"] == "*all*":
            lines.append(f"| all cycles | {b['regen']} | {b['t_ad_s']:g} | {b['steps']} | | | | | | {b['criterion']} |")
            continue
        paper = ("n/a" if b["paper_t_ad_1s_rms_kmh"] is None else
                 f"{b['paper_t_ad_1s_rms_kmh']:.2f}, {b['paper_t_ad_1s_switches_per_min']:.2f}")
        lines.append(f"| {b['cycle']} | {b['regen']} | {b['t_ad_s']:g} | {b['steps']} | {b['speed_rms_kmh']:.2f} | "
                     f"{b['outside_pct']:.2f} | {b['switches_per_min']:.2f} | {references[(b['cycle'], b['regen'])]:.2f} | "
                     f"{paper} | {b['criterion']} |")
    return "\n".join(lines)
