"""Figures of a run directory, laid out like the paper's figures 9, 10, 21 and 22.

Panels: (a) target and actual speed with the regulation's tolerance band, (b) pedals alpha and
beta, (c) engine, ISG and powertrain torque, (d) SoC and engine speed.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from isg_hil.metrics import tolerance_band


class PlotError(ValueError):
    """The run directory cannot be plotted (one-line message)."""


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader)
            rows = [row for row in reader if len(row) == len(header)]
    except FileNotFoundError:
        raise PlotError(f"{path}: not found (is this a run directory written by 'isg-hil simulate'?)") from None
    except StopIteration:
        raise PlotError(f"{path}: empty file") from None
    try:
        data = np.array(rows, dtype=float)
    except ValueError as exc:
        raise PlotError(f"{path}: not a numeric timeseries ({exc})") from None
    if data.size == 0:
        raise PlotError(f"{path}: no complete rows")
    return {name: data[:, i] for i, name in enumerate(header)}


def plot_run(run_dir: Path, out_dir: Path | None = None, formats: tuple[str, ...] = ("png",)) -> list[Path]:
    """Draw `run_dir/timeseries.csv`; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else run_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    ts = read_timeseries(run_dir / "timeseries.csv")
    t = ts["t_s"]
    sample = float(np.median(np.diff(t))) if len(t) > 1 else 0.05
    low, high = tolerance_band(ts["v_target_kmh"], sample)

    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.fill_between(t, low, high, color="0.88", label="tolerance band (±2 km/h, ±1 s)")
    ax.plot(t, ts["v_target_kmh"], "k--", lw=1.6, label="target")
    ax.plot(t, ts["v_kmh"], "C0", lw=1.0, label="actual")
    ax.set_ylabel("vehicle speed (km/h)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("(a) speed", loc="left", fontsize=10)

    ax = axes[1]
    ax.plot(t, 100 * ts["alpha"], "C2", lw=1.0, label="gas pedal α")
    ax.plot(t, -100 * ts["beta"], "C3", lw=1.0, label="brake pedal β (shown negative)")
    ax.set_ylabel("pedal travel (%)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("(b) pedal inputs", loc="left", fontsize=10)

    ax = axes[2]
    ax.plot(t, ts["engine_torque_Nm"], "C1", lw=0.9, label="engine T_ice")
    ax.plot(t, ts["isg_torque_Nm"], "C4", lw=0.9, label="ISG T_isg")
    ax.plot(t, ts["engine_torque_Nm"] + ts["isg_torque_Nm"], "k", lw=0.7, alpha=0.7, label="T_ice + T_isg")
    ax.axhline(0, color="0.5", lw=0.5)
    ax.set_ylabel("torque (N m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("(c) powertrain torque", loc="left", fontsize=10)

    ax = axes[3]
    ax.plot(t, 100 * ts["soc"], "C5", lw=1.0, label="SoC")
    ax.set_ylabel("SoC (%)")
    ax.set_xlabel("time (s)")
    ax2 = ax.twinx()
    ax2.plot(t, ts["engine_speed_rpm"], "0.5", lw=0.6, label="engine speed")
    ax2.set_ylabel("engine speed (rpm)")
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)
    ax.set_title("(d) battery SoC and engine speed", loc="left", fontsize=10)

    written = []
    for fmt in formats:
        path = out_dir / f"run.{fmt}"
        fig.savefig(path, dpi=110)
        written.append(path)
    plt.close(fig)
    return written
