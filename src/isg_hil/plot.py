"""Figures of a run, from its directory or straight from its candump trace decoded with the DBC.

`run.png`, laid out like the paper's figures 9, 10, 21 and 22: (a) target and actual speed with
the regulation's tolerance band (a trace carries no target: actual speed only), (b) pedals alpha
and beta, (c) engine, ISG and powertrain torque, (d) SoC and engine speed.
`operating_points.png`, like figure 23: the engine's operating points over its BSFC map, and
those of a baseline run (e.g. the car without hybrid functions) when one is given.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from isg_hil.errors import UserError
from isg_hil.metrics import tolerance_band


class PlotError(ValueError, UserError):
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


#: timeseries column <- (DBC signal, factor to the column's unit)
TRACE_COLUMNS = {
    "v_kmh": ("VehicleSpeed", 1.0), "alpha": ("AccelPedal", 0.01), "beta": ("BrakePedal", 0.01),
    "engine_torque_Nm": ("EngineTorque", 1.0), "isg_torque_Nm": ("IsgTorque", 1.0), "soc": ("Soc", 0.01),
    "engine_speed_rpm": ("EngineSpeed", 1.0), "engine_state": ("EngineState", 1.0),
}


def run_metadata(path: Path) -> dict:
    """The summary.json of a run directory, or of the run a trace sits in ({} if none)."""
    import json

    base = path if path.is_dir() else path.parent
    try:
        return json.loads((base / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def band_tolerance_kmh(path: Path) -> float:
    """The speed tolerance of the run's cycle (summary.json), R83's 2 km/h for a run that does not say."""
    from isg_hil.cycles import CYCLES

    meta = run_metadata(path)
    stated = meta.get("speed_error_kmh", {}).get("tolerance_kmh")
    if stated is not None:
        return float(stated)
    return CYCLES[meta["cycle"]].tolerance_kmh if meta.get("cycle") in CYCLES else CYCLES["nedc"].tolerance_kmh


def timeseries_from_trace(trace: Path, time_scale: float | None = None, dbc: Path | None = None,
                          sample_s: float = 0.05, warn=None) -> dict[str, np.ndarray]:
    """The columns of `timeseries.csv` that the bus carries, decoded from a trace and sampled every
    `sample_s` of simulated time (each signal's latest value); the target speed is not on the bus."""
    from isg_hil.bus.codec import BusContract, ContractError
    from isg_hil.bus.trace import TraceError, decode_frames

    if time_scale is None:
        time_scale = float(run_metadata(trace).get("bus", {}).get("time_scale") or 1.0)
    wanted = {signal: column for column, (signal, _) in TRACE_COLUMNS.items()}
    series: dict[str, list] = {column: [] for column in TRACE_COLUMNS}
    t0 = None
    try:
        contract = BusContract(dbc)
        for t, name, values in decode_frames(trace, contract, warn):
            t0 = t if t0 is None else t0
            for signal, value in values.items():
                column = wanted.get(signal)
                value = getattr(value, "value", value)          # a named value (choice) -> its number
                if column is not None and isinstance(value, (int, float)):
                    series[column].append(((t - t0) * time_scale, float(value)))
    except (TraceError, ContractError) as exc:
        raise PlotError(str(exc)) from None
    missing = [c for c, rows in series.items() if not rows]
    if missing:
        raise PlotError(f"{trace}: no frames carrying {', '.join(TRACE_COLUMNS[c][0] for c in missing)}")
    end = max(rows[-1][0] for rows in series.values())
    grid = np.arange(0.0, end, sample_s)
    out = {"t_s": grid, "v_target_kmh": np.full(grid.shape, np.nan)}
    for column, rows in series.items():
        t, v = np.array(rows).T
        idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, None)
        out[column] = v[idx] * TRACE_COLUMNS[column][1]
    return out


def load_timeseries(path: Path, time_scale: float | None = None) -> dict[str, np.ndarray]:
    """A run directory's timeseries.csv, or the same columns decoded from a trace file."""
    path = Path(path)
    if path.is_dir():
        return read_timeseries(path / "timeseries.csv")
    if not path.exists():
        raise PlotError(f"{path}: no such run directory or trace")
    return timeseries_from_trace(path, time_scale)


def plot_run(run_dir: Path, out_dir: Path | None = None, formats: tuple[str, ...] = ("png",),
             baseline: Path | None = None, time_scale: float | None = None) -> list[Path]:
    """Draw a run directory or a trace (figures 9/10/21/22 and 23); returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else (run_dir if run_dir.is_dir() else run_dir.parent)
    out_dir.mkdir(parents=True, exist_ok=True)
    ts = load_timeseries(run_dir, time_scale)
    t = ts["t_s"]
    sample = float(np.median(np.diff(t))) if len(t) > 1 else 0.05
    has_target = not np.isnan(ts["v_target_kmh"]).all()

    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    ax = axes[0]
    if has_target:
        tolerance = band_tolerance_kmh(run_dir)
        low, high = tolerance_band(ts["v_target_kmh"], sample, tolerance)
        ax.fill_between(t, low, high, color="0.88", label=f"tolerance band (±{tolerance:.3g} km/h, ±1 s)")
        ax.plot(t, ts["v_target_kmh"], "k--", lw=1.6, label="target")
    ax.plot(t, ts["v_kmh"], "C0", lw=1.0, label="actual" if has_target else "actual (from the trace; no target on the bus)")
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

    written = _save(fig, out_dir, "run", formats)
    written += plot_operating_points(run_dir, ts, out_dir, formats, baseline, time_scale)
    return written


def _save(fig, out_dir: Path, name: str, formats) -> list[Path]:
    import matplotlib.pyplot as plt

    written = []
    for fmt in formats:
        path = out_dir / f"{name}.{fmt}"
        fig.savefig(path, dpi=110)
        written.append(path)
    plt.close(fig)
    return written


def plot_operating_points(run: Path, ts: dict, out_dir: Path, formats, baseline: Path | None,
                          time_scale: float | None) -> list[Path]:
    """Figure 23: engine operating points (running, positive torque) over the BSFC map."""
    import matplotlib.pyplot as plt

    from isg_hil import config, sim
    from isg_hil.options import VARIANTS, RunOptions
    from isg_hil.plant import engine
    from isg_hil.units import RPM

    variant = run_metadata(run).get("variant", "torquesplit")
    cal = config.load_calibration()
    p = sim.Records.of(cal, RunOptions(variant=variant if variant in VARIANTS else "torquesplit")).params[0]
    rpm = np.linspace(800, 6000, 80)
    torque_max = np.array([engine.max_torque(p, n * RPM) for n in rpm])
    torque = np.linspace(5, torque_max.max(), 70)
    bsfc = np.array([[engine.bsfc(p, n * RPM, q) if q <= engine.max_torque(p, n * RPM) else np.nan
                      for n in rpm] for q in torque])

    fig, ax = plt.subplots(figsize=(9, 6), constrained_layout=True)
    levels = [240, 250, 260, 275, 300, 330, 370, 420, 500, 600]
    contours = ax.contour(rpm, torque, bsfc, levels=levels, colors="0.55", linewidths=0.7)
    ax.clabel(contours, fmt="%d", fontsize=7)
    ax.plot(rpm, torque_max, "k", lw=1.4, label="full load")
    eline_rpm = np.linspace(1000, 6000, 60)
    ax.plot(eline_rpm, [engine.eline(p, n * RPM) for n in eline_rpm], "k:", lw=1.2, label="E-line (best BSFC)")

    def points(series):
        on = (series["engine_torque_Nm"] > 0.5) & (series["engine_speed_rpm"] > 500)
        if "engine_state" in series:
            on &= series["engine_state"] != 0
        return series["engine_speed_rpm"][on], series["engine_torque_Nm"][on]

    if baseline is not None:
        bx, by = points(load_timeseries(Path(baseline), time_scale))
        ax.scatter(bx, by, s=4, c="0.35", alpha=0.35, label=f"baseline: {Path(baseline).name}")
    x, y = points(ts)
    ax.scatter(x, y, s=4, c="C3", alpha=0.5, label=f"{run.name} ({variant})")
    ax.set_xlabel("engine speed (rpm)")
    ax.set_ylabel("engine brake torque (N m)")
    ax.set_title("engine operating points over the BSFC map (g/kWh), as figure 23", fontsize=10)
    ax.set_xlim(rpm[0], rpm[-1])
    ax.set_ylim(0, torque_max.max() * 1.05)
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, out_dir, "operating_points", formats)


def plot_trace_signals(trace: Path, contract, signals: list[str], out: Path | None, time_scale: float,
                       warn=None) -> Path:
    """One panel per signal, decoded from a trace, against simulated time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from isg_hil.bus.trace import decode_frames

    owner = {s.name: c for c in contract.commands + contract.status for s in c.message.signals}
    unknown = [s for s in signals if s not in owner]
    if unknown:
        raise PlotError(f"no signal {unknown[0]} in {contract.path}")
    data: dict[str, list] = {s: [] for s in signals}
    t0 = None
    for t, name, values in decode_frames(trace, contract, warn):
        t0 = t if t0 is None else t0
        for s in signals:
            value = getattr(values.get(s), "value", values.get(s))    # a named value (choice) -> its number
            if isinstance(value, (int, float)):
                data[s].append(((t - t0) * time_scale, value))
    fig, axes = plt.subplots(len(signals), 1, figsize=(11, 2.3 * len(signals) + 0.6), sharex=True,
                             constrained_layout=True, squeeze=False)
    for ax, s in zip(axes[:, 0], signals):
        rows = np.array(data[s]) if data[s] else np.empty((0, 2))
        ax.step(rows[:, 0], rows[:, 1], where="post", lw=0.9)
        unit = owner[s].message.get_signal_by_name(s).unit
        ax.set_ylabel(f"{s}" + (f" ({unit})" if unit else ""), fontsize=8)
        ax.set_title(f"{owner[s].name}.{s}", loc="left", fontsize=9)
    axes[-1, 0].set_xlabel("time (s, simulated)")
    out = Path(out) if out is not None else Path(trace).with_suffix(".png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
