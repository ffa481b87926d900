"""The live dashboard of `isg-hil run` and `isg-hil plant`: a rich view in a process of its own.

The plant loop must not pay for drawing: every 0.2 s of wall time it sends one small snapshot
(plain numbers, about 30 µs to pickle and send) through a pipe, and this process renders the latest
one at 5 Hz. It ignores SIGINT (Ctrl-C stops the plant, which then closes the pipe) and ends when
the pipe closes.
"""

from __future__ import annotations

import multiprocessing
import os
import signal

from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

REFRESH_S = 0.2


def _bar(value: float, low: float, high: float, width: int = 16) -> str:
    share = 0.0 if high <= low else min(1.0, max(0.0, (value - low) / (high - low)))
    filled = int(round(share * width))
    return "█" * filled + "·" * (width - filled)


def render(s: dict):
    """The dashboard for one snapshot (see `PlantProcess.snapshot` for the keys)."""
    v, target, lo, hi = s["v_kmh"], s["v_target_kmh"], s["band_low_kmh"], s["band_high_kmh"]
    inside = lo <= v <= hi
    drive = Table.grid(padding=(0, 2))
    drive.add_column(style="bold")
    drive.add_column(justify="right")
    drive.add_column()
    drive.add_row("speed", f"{v:6.1f} km/h", Text(f"target {target:5.1f} [{lo:5.1f}, {hi:5.1f}] "
                                                   f"{'ok' if inside else 'OUT'}",
                                                   style="green" if inside else "bold red"))
    drive.add_row("gas α", f"{100 * s['alpha']:6.1f} %", _bar(s["alpha"], 0, 1))
    drive.add_row("brake β", f"{100 * s['beta']:6.1f} %", _bar(s["beta"], 0, 1))
    drive.add_row("driver", s["driver_state"], f"gear {s['gear']}  clutch {s['clutch']}")
    drive.add_row("engine", f"{s['engine_rpm']:6.0f} rpm", f"{s['engine_Nm']:6.1f} N m  {s['engine_state']}")
    drive.add_row("ISG", f"{s['isg_rpm']:6.0f} rpm", f"{s['isg_Nm']:6.1f} N m")
    drive.add_row("SoC", f"{100 * s['soc']:6.2f} %", _bar(s["soc"], 0.3, 0.8))
    drive.add_row("fuel", f"{s['fuel_g']:6.1f} g", f"{s['distance_km']:.3f} km")

    bus = Table(box=None, padding=(0, 1), header_style="bold")
    for col in ("message", "period ms", "DBC ms", "E2E", "t/o"):
        bus.add_column(col, justify="left" if col == "message" else "right")
    for name, m in s["messages"].items():
        period = "-" if m["period_ms"] is None else f"{m['period_ms']:.2f}"
        off = m["period_ms"] is not None and abs(m["period_ms"] / m["cycle_ms"] - 1) > 0.05
        bus.add_row(name, Text(period, style="red" if off else ""), f"{m['cycle_ms']:g}",
                    Text(str(m["e2e"]), style="red" if m["e2e"] else ""),
                    Text(str(m["timeouts"]), style="red" if m["timeouts"] else ""))
    loop = (f"loop: lateness p99 {s['jitter_us_p99']:.0f} µs (last second), max {s['jitter_us_max']:.0f} µs, "
            f"deadline misses {s['deadline_misses']}   safe state {s['safe_state_s']:.2f} s"
            f"{'  [bold red]IN SAFE STATE[/]' if s['in_safe_state'] else ''}")
    share = s["t"] / s["t_end"] if s["t_end"] else 1.0
    progress = Text(f"{_bar(share, 0.0, 1.0, 60)} {100 * share:5.1f} % of the cycle")
    title = (f"isg-hil {s['cycle']}  t = {s['t']:7.2f} / {s['t_end']:.0f} s  ×{s['time_scale']:g}  "
             f"on {s['bus']}  HCU pid {s['hcu_pid'] or '-'}")
    panels = Table.grid(padding=(0, 1), expand=True)
    panels.add_column(ratio=1)
    panels.add_column(ratio=1)
    panels.add_row(Panel(drive, title="vehicle", title_align="left"),
                   Panel(bus, title="bus health (measured period vs DBC)", title_align="left"))
    return Panel(Group(progress, panels, Text.from_markup(loop)), title=title, title_align="left")


def _main(conn) -> None:
    from rich.live import Live

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(10)            # drawing yields to the plant loop and the HCU
    except OSError:
        pass
    latest = None
    with Live(Text("isg-hil: waiting for the HCU ..."), auto_refresh=False, transient=False) as live:
        while True:
            try:
                if conn.poll(REFRESH_S):
                    while conn.poll():
                        latest = conn.recv()
                    if latest is None:
                        break
                    live.update(render(latest), refresh=True)
            except (EOFError, OSError):
                break


class Dashboard:
    """The plant side: start the dashboard process, send it snapshots, close it."""

    def __init__(self):
        context = multiprocessing.get_context("spawn")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_main, args=(child,), daemon=True, name="isg-hil-dashboard")
        self.process.start()
        child.close()

    def update(self, snapshot: dict) -> None:
        try:
            self.conn.send(snapshot)
        except (OSError, BrokenPipeError):
            pass

    def close(self) -> None:
        try:
            self.conn.send(None)
            self.conn.close()
        except (OSError, BrokenPipeError):
            pass
        self.process.join(3)
        if self.process.is_alive():
            self.process.terminate()
