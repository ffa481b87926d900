"""A run directory: `summary.json` and `timeseries.csv`, written in one place for every kind of run
(`simulate`, `plant`, `run`, a harness scenario), and its short summary on the terminal."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from isg_hil import config, metrics
from isg_hil.sim import TIMESERIES_COLUMNS, RunResult


def summary_of(result: RunResult, cal: config.Calibration, cycle_name: str, repeat: int,
               segment: tuple[float | None, float | None] | None = None, **extra) -> dict:
    """`summary.json` of a run: the figures of `metrics.summarise`, which code ran the model
    (`loop`: "compiled" or "python"), the segment, whether it completed, and `extra` sections."""
    summary = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, cycle_name, repeat)
    summary["loop"] = result.loop
    if segment is not None:
        summary["segment_s"] = [segment[0] or 0.0, segment[1]]
    summary.update(extra)
    return summary


def write_run(out: Path, summary: dict, rows: list) -> None:
    out = Path(out)
    with (out / "timeseries.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(TIMESERIES_COLUMNS)
        writer.writerows([f"{x:.6g}" if isinstance(x, float) else x for x in row] for row in rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def _causes(c: dict) -> str:
    if not c["events"]:
        return "none"
    chance = f"; by chance {c['by_chance_pct']:g} %" if "by_chance_pct" in c else ""
    freeze = f", {c['after_machine_freeze']} after a machine freeze" if "after_machine_freeze" in c else ""
    return (f"{c['after_plant_stall']} after a plant stall, {c['after_relay_cpu_wait']} after a relay CPU wait, "
            f"{c['after_hcu_cpu_wait']} after an HCU CPU wait{freeze}, {c['unexplained']} unexplained "
            f"(stretches >= {c['min_stretch_ms']:g} ms{chance})")


def _bus_rows(bus: dict | None) -> list[tuple[str, str]]:
    """What a bus run must tell at once: lost peers, the safe state, and whether the bench kept time."""
    if not bus:
        return []
    stalls = bus.get("bench_stalls", [])
    worst = max(stalls, key=lambda e: e[2], default=None)
    loop = bus.get("loop", {})
    rows = [
        ("time scale", f"{bus['time_scale']:g}x on {bus['interface']}"),
        ("peer timeouts / safe state", f"{bus['timeouts']} / {bus['safe_state_s']:.2f} s "
                                       f"in {len(bus.get('safe_state_events', []))} event(s)"),
        *([("safe-state events: causes", _causes(bus["safe_state_causes"]))] if bus.get("safe_state_causes") else []),
        ("E2E errors", str(bus["e2e_errors"])),
        ("bench stalls (events >= 1 ms late)",
         "none" if worst is None else f"{len(stalls) + bus.get('bench_stalls_dropped', 0)}, "
                                      f"worst {worst[2]:.1f} ms at t = {worst[0]:.1f} s"),
        *([("cycles the bench started a cycle late", f"{bus['late_cycles']} (not counted by the command timeouts)")]
          if bus.get("late_cycles") else []),
    ]
    for key, what in (("hcu_cpu_waits", "HCU CPU waits (runnable, no core)"),
                      ("relay_cpu_waits", "relay CPU waits (runnable, no core)"),
                      ("machine_freezes", "machine freezes (a CPU lost to every task)")):
        if key in bus:
            worst = max(bus[key], key=lambda e: e[2], default=None)
            rows.append((what, "none" if worst is None else
                         f"{len(bus[key])}, worst {worst[2]:.1f} ms at t = {worst[0]:.1f} s"))
    if loop:
        from isg_hil.realtime.loop import kept_time, missed_pct

        events = loop.get("events", loop.get("steps", 0))
        rows.append(("plant loop deadline misses", f"{loop.get('deadline_misses', 0)} of {events} wakes "
                                                    f"({missed_pct(loop):.1f} %), worst "
                                                    f"{loop.get('jitter_us_max', 0) / 1e3:.1f} ms late"))
        rows.append(("bench kept the time scale", "yes" if kept_time(loop) else
                     "NO: not a real-time result; lower --time-scale"))
    cpu = bus.get("cpu_per_sim_s")
    if cpu:
        shown = [f"{name} {value:.3f}" for name, value in cpu.items() if value is not None and name != "model"]
        floor = f" (the compiled model itself {cpu['model']:.4f})" if cpu.get("model") is not None else ""
        rows.append(("CPU s per simulated s", ", ".join(shown) + floor))
    if bus.get("host_steal_pct") is not None:
        rows.append(("CPU taken by the host (steal)", f"{bus['host_steal_pct']:.1f} % of the machine's CPU time"))
    if bus.get("hcu_dtcs") is not None:
        held = bus["hcu_dtcs"]
        text = held.get("error") or ", ".join(_dtc_shown(d) for d in held["dtcs"]
                                              if {"confirmedDTC", "pendingDTC", "testFailed"} & set(d["bits"])) or "none"
        rows.append(("HCU DTCs at the end (read over UDS)", text))
    for name, m in bus.get("memory", {}).get("processes", {}).items():
        growth = f", {m['growth_pct']:+.1f} % after the first cycle" if "growth_pct" in m else ""
        rows.append((f"memory: {name}", f"{m['max_MB']:.0f} MB max{growth}"))
    return rows


def _dtc_shown(d: dict) -> str:
    """A DTC as the result table shows it, with whether this run failed it: the HCU's memory is kept
    across runs, and an HCU start is an operation cycle (testFailedThisOperationCycle)."""
    bits = set(d["bits"])
    held = "confirmed" if "confirmedDTC" in bits else "pending" if "pendingDTC" in bits else "stored"
    when = ("failing now" if "testFailed" in bits else "failed in this run" if "testFailedThisOperationCycle" in bits
            else "not failed in this run")
    return f"{d['dtc']} {held} ({when})"


def _plant_rows(plant: dict | None) -> list[tuple[str, str]]:
    """A plant FMU: which it was and which of the boundary's outputs it does not give (their
    figures above are then zero, not measured)."""
    if not plant:
        return []
    rows = [("plant", f"FMU {plant['fmu']}")]
    if plant.get("outputs_not_given"):
        rows.append(("not given by the plant FMU (shown as 0)", ", ".join(plant["outputs_not_given"])))
    return rows


def print_summary(out: Path, s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    repeat = f" x{s['repeat']}" if s["repeat"] > 1 else ""
    table = Table(title=f"{s['cycle']}{repeat}  driver={s['driver']} regen={s['regen']} variant={s['variant']}")
    table.add_column("figure")
    table.add_column("value", justify="right")
    e, err = s["energy_kJ"], s["speed_error_kmh"]
    for name, value in [
        ("distance", f"{s['distance_km']:.3f} km"),
        ("speed error rms / max", f"{err['rms']:.2f} / {err['max_abs']:.2f} km/h"),
        ("outside tolerance", f"{err['outside_tolerance_s']:.2f} s"),
        ("pedal switches", f"{s['pedal']['switches']} ({s['pedal']['switches_per_min']:.2f}/min)"),
        ("air / roll", f"{e['air']:.0f} / {e['roll']:.0f} kJ"),
        ("engine loss / kinetic", f"{e['engine_loss']:.0f} / {e['kinetic']:.0f} kJ"),
        ("mech brake / regen", f"{e['mech_brake']:.0f} / {e['regen']:.0f} kJ"),
        ("SoC start -> end", f"{s['soc']['start']:.3f} -> {s['soc']['end']:.3f}"),
        ("fuel", f"{s['fuel']['grams']:.1f} g, {s['fuel']['l_per_100km']:.2f} L/100 km"),
        ("real-time factor", f"{_factor(s['realtime_factor'])} ({s['loop']} model)"),
        *_bus_rows(s.get("bus")),
        *_plant_rows(s.get("plant")),
    ]:
        table.add_row(name, value)
    Console().print(table)
    print(out)


def _factor(x: float) -> str:
    """A real-time factor as shown: whole above 10 (11,850x), two significant digits below (0.25x
    in the vcan VM, where a whole number showed 0x)."""
    return f"{x:,.0f}x" if x >= 10 else f"{x:.2g}x"
