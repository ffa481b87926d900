"""`isg-hil optimal`: the fuel lower bound of a cycle by dynamic programming (`optimal/dp.py`).

The bound is for the torque-split hybrid: the ISG torque is optimised over the whole cycle with
its speed, gears and clutch states given; the engine is off where stop-start stops it, in fuel cut
wherever the demand is below its drag (that is always optimal), and regeneration is limited by
the ISG and the battery only, not by the REG3 curves: the bound is over what the hardware can do.
The SoC ends at least where it started (or at `terminal_soc`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from isg_hil.errors import UserError


class OptimalError(ValueError, UserError):
    """An option of the bound that is wrong (one-line message)."""


@dataclass(frozen=True)
class Bound:
    cycle: str
    step_s: float
    soc_step: float
    soc_points: int
    controls: int
    soc_initial: float
    soc_terminal_min: float
    t: np.ndarray              # start of each step (s)
    v_kmh: np.ndarray          # the step's mean speed
    mode: np.ndarray
    omega: np.ndarray
    demand_Nm: np.ndarray
    isg_Nm: np.ndarray
    soc: np.ndarray            # at each step's start, and the end
    fuel_g: np.ndarray         # per step
    distance_km: float
    wall_s: float
    fuel_density_kg_per_L: float
    t_from: float | None = None
    t_to: float | None = None
    ecus: object = None

    @property
    def fuel_total_g(self) -> float:
        return float(self.fuel_g.sum())

    @property
    def l_per_100km(self) -> float:
        return self.fuel_total_g / 1000.0 / self.fuel_density_kg_per_L / (self.distance_km / 100.0)


def fuel_bound(cycle_name: str = "nedc", step_s: float = 1.0, soc_step: float = 0.0005, controls: int = 40,
               soc_initial: float | None = None, terminal_soc: float | None = None, t_from: float | None = None,
               t_to: float | None = None, ecus=None) -> Bound:
    """The least fuel over the cycle (module docstring)."""
    from isg_hil import config, records
    from isg_hil.cycles import load_cycle
    from isg_hil.optimal import dp
    from isg_hil.options import RunOptions
    from isg_hil.sim import Records, cycle_arrays

    cal = config.load_calibration(ecus)
    lo, hi = cal.bms.soc_hard_min, cal.bms.soc_hard_max
    if soc_initial is not None and not lo < soc_initial < hi:
        raise OptimalError(f"--soc {soc_initial:g} outside the battery's hard limits ({lo:g}, {hi:g})")
    opts = RunOptions(variant="torquesplit", soc_initial=soc_initial)
    rec = Records.of(cal, opts)
    p = rec.params[0]
    per_step = int(round(step_s / opts.cycle_s))
    if per_step < 2 or abs(per_step * opts.cycle_s - step_s) > 1e-9:
        raise OptimalError(f"--step {step_s:g} s must be a whole number (>= 2) of controller cycles of {opts.cycle_s:g} s")
    if not 0.0 < soc_step <= 0.05:
        raise OptimalError(f"--soc-step {soc_step:g} must be in (0, 0.05]")
    if controls < 2:
        raise OptimalError(f"--controls {controls} must be at least 2")
    cycle = load_cycle(cycle_name, opts.cycle_s, 1, t_from, t_to)
    speed, gear, clutch_open, gear_change = cycle_arrays(cycle)
    n = (len(speed) - 1) // per_step
    if n < 1:
        raise OptimalError(f"the segment ({cycle.duration_s:g} s) is shorter than one DP step of {step_s:g} s")
    omega, demand, mode = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)
    dp.step_demands(p, speed, gear, clutch_open, gear_change, per_step, omega, demand, mode)

    n_soc = int(round((hi - lo) / soc_step)) + 1
    soc0 = float(p["soc_initial"])
    soc_end = soc0 if terminal_soc is None else float(terminal_soc)
    if not lo < soc_end < hi:
        raise OptimalError(f"terminal SoC {soc_end:g} outside the battery's hard limits ({lo:g}, {hi:g})")
    cost = np.zeros((n + 1, n_soc))
    grid = lo + np.arange(n_soc) * soc_step
    cost[n] = np.where(grid >= soc_end - 0.5 * soc_step, 0.0, dp.INFEASIBLE)
    state = records.initial_state(rec.params)
    started = time.perf_counter()
    dp.backward(rec.params, state, omega, demand, mode, step_s, lo, soc_step, controls, cost)
    soc, isg, fuel = np.zeros(n + 1), np.zeros(n), np.zeros(n)
    dp.forward(rec.params, state, omega, demand, mode, step_s, lo, soc_step, controls, cost, soc0, soc, isg, fuel)
    wall = time.perf_counter() - started
    if cost[0, int(round((soc0 - lo) / soc_step))] >= dp.INFEASIBLE:
        raise OptimalError(f"no feasible torque split reaches SoC {soc_end:g} at the end from {soc0:g}")
    t = np.arange(n) * step_s
    v_kmh = 0.5 * (speed[: n * per_step: per_step] + speed[per_step: (n + 1) * per_step: per_step]) * 3.6
    distance_km = float(np.sum(v_kmh) * step_s / 3600.0)
    return Bound(cycle_name, step_s, soc_step, n_soc, controls, soc0, soc_end, t, v_kmh, mode, omega, demand, isg, soc,
                 fuel * 1000.0, distance_km, wall, cal.ems.fuel_density_kg_per_L, t_from, t_to, ecus)


@dataclass(frozen=True)
class Replay:
    """The DP's torque split driven in the forward closed loop (`hcu/oracle.py`), against the DP
    re-solved to end at the replay's own SoC (a fair comparison: the same charge left)."""

    fuel_g: float
    soc_end: float
    bound_at_soc_end_g: float
    regen: str

    @property
    def gap_pct(self) -> float:
        return 100.0 * (self.fuel_g / self.bound_at_soc_end_g - 1.0)


def replay(bound: Bound, regen: str = "reg1") -> Replay:
    """Replay `bound`'s ISG torque with the look-ahead driver, then the DP to the replay's end SoC."""
    from isg_hil import config, metrics, sim
    from isg_hil.cycles import load_cycle
    from isg_hil.options import RunOptions

    cal = config.load_calibration(bound.ecus)
    opts = RunOptions(regen=regen, soc_initial=bound.soc_initial)
    result = sim.run(load_cycle(bound.cycle, opts.cycle_s, 1, bound.t_from, bound.t_to), cal, opts,
                     oracle=(bound.step_s, bound.isg_Nm))
    s = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, bound.cycle, 1)
    again = fuel_bound(bound.cycle, bound.step_s, bound.soc_step, bound.controls, bound.soc_initial,
                       s["soc"]["end"], bound.t_from, bound.t_to, bound.ecus)
    return Replay(s["fuel"]["grams"], s["soc"]["end"], again.fuel_total_g, regen)


def rule_based_beside(bound: Bound, out: Path) -> dict:
    """Our HCU (hcu.toml's split, REG3, the look-ahead driver) on the bound's segment from the same
    SoC: its run directory `out` and its summary (`rundir.summary_of`)."""
    from isg_hil import config, sim
    from isg_hil.cycles import load_cycle
    from isg_hil.options import RunOptions
    from isg_hil.rundir import summary_of, write_run

    cal = config.load_calibration(bound.ecus)
    opts = RunOptions(driver="lookahead", regen="reg3", variant="torquesplit", soc_initial=bound.soc_initial)
    result = sim.run(load_cycle(bound.cycle, opts.cycle_s, 1, bound.t_from, bound.t_to), cal, opts)
    summary = summary_of(result, cal, bound.cycle, 1, (bound.t_from, bound.t_to))
    out.mkdir(parents=True, exist_ok=True)
    write_run(out, summary, result.timeseries)
    return summary


def write_replay(again: Replay, out: Path) -> Path:
    """replay.json: the optimum replayed in the closed loop against the DP to the same end SoC."""
    path = out / "replay.json"
    path.write_text(json.dumps({"fuel_g": again.fuel_g, "soc_end": again.soc_end,
                                "bound_at_soc_end_g": again.bound_at_soc_end_g,
                                "gap_pct": again.gap_pct, "regen": again.regen}, indent=1) + "\n")
    return path


def write_bound(bound: Bound, out: Path, rule_based_dir: Path | None = None) -> list[Path]:
    """optimal.csv (the trajectories), summary.json, and optimal.png beside the rule-based HCU's run."""
    out.mkdir(parents=True, exist_ok=True)
    table = out / "optimal.csv"
    rpm = bound.omega * 30.0 / np.pi
    with table.open("w") as f:
        f.write("t_s,v_kmh,mode,engine_speed_rpm,crank_demand_Nm,isg_torque_Nm,engine_torque_Nm,soc,fuel_g\n")
        for j in range(len(bound.t)):
            engine = bound.demand_Nm[j] - bound.isg_Nm[j] if bound.mode[j] else 0.0
            f.write(f"{bound.t[j]:g},{bound.v_kmh[j]:.4f},{bound.mode[j]},{rpm[j]:.1f},{bound.demand_Nm[j]:.3f},"
                    f"{bound.isg_Nm[j]:.3f},{engine:.3f},{bound.soc[j]:.6f},{bound.fuel_g[j]:.6f}\n")
    summary = {"cycle": bound.cycle, "fuel_g": bound.fuel_total_g, "l_per_100km": bound.l_per_100km,
               "distance_km": bound.distance_km, "soc_start": bound.soc_initial, "soc_end": float(bound.soc[-1]),
               "soc_terminal_min": bound.soc_terminal_min, "step_s": bound.step_s, "soc_step": bound.soc_step,
               "soc_points": bound.soc_points, "controls": bound.controls, "wall_s": bound.wall_s}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    paths = [table, out / "summary.json"]
    paths.append(_plot(bound, out / "optimal.png", rule_based_dir))
    return paths


def _plot(bound: Bound, path: Path, rule_based_dir: Path | None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True, constrained_layout=True)
    axes[0].plot(bound.t, bound.v_kmh, "k", lw=1)
    axes[0].set_ylabel("speed (km/h)")
    axes[1].plot(np.r_[bound.t, bound.t[-1] + bound.step_s], bound.soc, "C0", label="DP optimum")
    axes[2].plot(bound.t, bound.isg_Nm, "C0", lw=0.8, label="DP optimum")
    if rule_based_dir is not None:
        import csv

        with (rule_based_dir / "timeseries.csv").open() as f:
            rows = list(csv.DictReader(f))
        t = np.array([float(r["t_s"]) for r in rows])
        axes[1].plot(t, [float(r["soc"]) for r in rows], "C1", label="rule-based HCU")
        axes[2].plot(t, [float(r["isg_torque_Nm"]) for r in rows], "C1", lw=0.6, alpha=0.8, label="rule-based HCU")
    axes[1].set_ylabel("SoC")
    axes[2].set_ylabel("ISG torque (N m)")
    axes[2].set_xlabel("t (s)")
    for ax in axes[1:]:
        ax.legend(loc="upper left", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{bound.cycle}: least fuel {bound.fuel_total_g:.1f} g ({bound.l_per_100km:.2f} L/100 km)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
