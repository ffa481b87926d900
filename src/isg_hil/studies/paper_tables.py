"""The tables of docs/results.md that the offline loop computes: the paper's figures 9, 10 and 21,
the whole NEDC, Table 1, figure 7 and Table 3, as markdown, and their place in that file.

    python -m isg_hil.studies.paper_tables [--write docs/results.md] [--check docs/results.md]

Each table sits in the page between `<!-- generated: NAME -->` and `<!-- end generated: NAME -->`;
`--write` replaces what lies between (the analysis around them is hand-written), `--check` exits 1
naming each table that differs from what the code computes. The paper's columns are the paper's
(Shen et al. 2010, Tables 1 and 3, figure 7, section 5).
"""

from __future__ import annotations

import argparse
import sys
from functools import lru_cache
from pathlib import Path

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions


@lru_cache(maxsize=None)
def summary(driver="lookahead", regen="reg3", variant="torquesplit", t_to=None, repeat=1) -> dict:
    """The summary of one offline NEDC run (dt = 1 ms, our calibration)."""
    cal = config.load_calibration()
    cycle = load_cycle("nedc", 0.01, repeat, None, t_to)
    result = sim.run(cycle, cal, RunOptions(driver=driver, regen=regen, variant=variant, dt=0.001))
    return metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", repeat)


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def pedal_oscillation() -> str:
    rows = []
    for label, driver, regen, paper in [("conventional PI, REG3 (fig. 9)", "pi", "reg3", "oscillates at t ≈ 25 s and 92 s"),
                                        ("conventional PI, off (fig. 10)", "pi", "off", "no oscillation"),
                                        ("rule-based look-ahead, REG3 (fig. 21)", "lookahead", "reg3", "no oscillation")]:
        s = summary(driver, regen, t_to=100.0)
        rows.append([label, str(s["pedal"]["switches"]), f"{s['speed_error_kmh']['rms']:.2f} km/h", paper])
    return _table(["driver, regeneration", "pedal switches", "speed RMS error", "paper"], rows)


def whole_nedc() -> str:
    s = summary()
    e, duration = s["speed_error_kmh"], s["duration_s"]
    return _table(["figure", "value", "required"], [
        ["outside the tolerance band", f"{e['outside_tolerance_s']:.2f} s of {duration:.0f} s",
         f"≤ 2 % ({0.02 * duration:.1f} s)"],
        ["pedal switches", f"{s['pedal']['switches_per_min']:.1f} / min", "≤ 5 / min"],
        ["distance", f"{s['distance_km']:.3f} km", "11.013 km ± 1 %"],
        ["speed error RMS / max", f"{e['rms']:.2f} / {e['max_abs']:.1f} km/h", ""],
        ["engine off (IdleStop)", f"{s['engine_off_s']:.0f} s", ""]])


def table1() -> str:
    e = summary(regen="off")["energy_kJ"]
    rows = [[label, f"{e[key]:.0f}", paper, required] for label, key, paper, required in [
        ("E_air", "air", "1511", "±5 %"), ("E_roll", "roll", "2705", "±5 %"),
        ("E_loss,eng (engine friction work)", "engine_loss", "2832", "±25 %"),
        ("E_kn", "kinetic", "1918", "±10 %"), ("E_brk", "mech_brake", "950", "±25 %")]]
    return _table(["kJ", "here", "paper", "required"], rows)


def figure7() -> str:
    rows = []
    for label, regen, paper in [("off", "off", "0 (950 braking)"), ("REG1 (brake travel, blended)", "reg1", "685"),
                                ("REG2 (REG1 + 10 % DoD)", "reg2", "676"),
                                ("REG3 (engine speed, phases 1/2)", "reg3", "565")]:
        e = summary(regen=regen)["energy_kJ"]
        rows.append([label, f"{e['regen']:.0f}", f"{e['mech_brake']:.0f}", paper])
    return _table(["strategy", "regenerated (kJ)", "friction brake (kJ)", "paper regenerated"], rows)


def table3() -> str:
    fuel = {v: summary(variant=v)["fuel"]["l_per_100km"] for v in ("base16", "base13", "stopstart")}
    fuel["torquesplit"] = summary(repeat=5)["fuel"]["last_cycle_l_per_100km"]     # SoC-balanced, as the paper
    rows = []
    for label, variant, paper, paper_gain in [("base16 (1.6 L conventional)", "base16", "7.34", "–"),
                                              ("base13 (1.3 L, hybrid functions off)", "base13", "6.87", "6.4 %"),
                                              ("stopstart", "stopstart", "6.68", "9.0 %"),
                                              ("torquesplit (last of five NEDCs, SoC-balanced)", "torquesplit", "6.38",
                                               "13.1 %")]:
        gain = "–" if variant == "base16" else f"{100 * (1 - fuel[variant] / fuel['base16']):.1f} %"
        rows.append([label, f"{fuel[variant]:.2f}", gain, paper, paper_gain])
    return _table(["variant", "here L/100 km", "improvement", "paper L/100 km", "paper improvement"], rows)


TABLES = {"pedal_oscillation": pedal_oscillation, "whole_nedc": whole_nedc, "table1": table1, "figure7": figure7,
          "table3": table3}


def markers(name: str) -> tuple[str, str]:
    return f"<!-- generated: {name} -->", f"<!-- end generated: {name} -->"


def block(text: str, name: str) -> str | None:
    """What the page holds between the markers of table `name` (None: no such markers)."""
    begin, end = markers(name)
    if begin not in text or end not in text:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def write(text: str) -> str:
    """The page with every table replaced by what the code computes now."""
    for name, make in TABLES.items():
        begin, end = markers(name)
        if block(text, name) is None:
            raise ValueError(f"no markers {begin} ... {end} in the page")
        head, rest = text.split(begin, 1)
        text = f"{head}{begin}\n{make()}\n{end}{rest.split(end, 1)[1]}"
    return text


def differing(text: str) -> list[str]:
    """The tables whose committed text is not what the code computes now."""
    return [name for name, make in TABLES.items() if block(text, name) != make()]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m isg_hil.studies.paper_tables", description=__doc__.splitlines()[0])
    p.add_argument("--write", type=Path, metavar="PAGE", help="replace the tables of PAGE (docs/results.md)")
    p.add_argument("--check", type=Path, metavar="PAGE", help="exit 1 if a table of PAGE differs from the code's")
    args = p.parse_args(argv)
    try:
        if args.write:
            args.write.write_text(write(args.write.read_text()))
        if args.check:
            stale = differing(args.check.read_text())
            if stale:
                print(f"{args.check}: tables not what the code computes: {', '.join(stale)} "
                      f"(python -m isg_hil.studies.paper_tables --write {args.check})", file=sys.stderr)
                return 1
        if not (args.write or args.check):
            for name, make in TABLES.items():
                print(f"{markers(name)[0]}\n{make()}\n{markers(name)[1]}\n")
    except (OSError, ValueError) as exc:
        print(f"paper_tables: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
