"""The tables of docs/results.md that the offline loop computes, as markdown, and their place in
that file: the paper's figures 9, 10 and 21, the whole NEDC, Table 1, figure 7 and Table 3; its open
questions (the look-ahead study's choices, the new cycles at the paper's settings, figures 9/10/21
on the WLTC); the optimum (Table 3 extended with the ECMS HCU and the DP bound, the DP's replay).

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

import numpy as np

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions

COLUMNS = sim.TIMESERIES_COLUMNS


@lru_cache(maxsize=None)
def summary(driver="lookahead", regen="reg3", variant="torquesplit", t_to=None, repeat=1, cycle="nedc",
            strategy=None) -> dict:
    """The summary of one offline run (dt = 1 ms, our calibration; `strategy` overrides hcu.strategy)."""
    return _run(driver, regen, variant, t_to, repeat, cycle, strategy)[0]


@lru_cache(maxsize=None)
def _run(driver, regen, variant, t_to, repeat, cycle, strategy):
    cal = config.load_calibration()
    if strategy is not None:
        cal = config.with_overrides(cal, {"hcu.strategy": strategy}, "paper_tables")
    drive = load_cycle(cycle, 0.01, repeat, None, t_to)
    result = sim.run(drive, cal, RunOptions(driver=driver, regen=regen, variant=variant, dt=0.001))
    return metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, cycle, repeat), result, drive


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


def lookahead_best() -> str:
    """The look-ahead study's choices over its default grid (`isg-hil study lookahead`)."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    from isg_hil.studies import lookahead as la

    study = la.Study(la.CYCLES, tuple(la.parse_range(la.T_AD)), la.STEPS, la.REGENS)
    with ProcessPoolExecutor(os.cpu_count() or 1) as executor:
        rows = la.run_study(study, executor)
    references = {(c, r): la.target_switches(c, r) for c in study.cycles for r in study.regens}
    return la.best_markdown(la.best_choices(rows), references)


FULL_PEDAL = 0.99           # a pedal travel counted as full load in `new_cycles`


def new_cycles() -> str:
    rows = []
    for name in ("wltc3b", "udds", "hwfet", "us06"):
        s, result, drive = _run("lookahead", "reg3", "torquesplit", None, 1, name, None)
        e = s["speed_error_kmh"]
        table_km = drive.distance_m / 1000.0
        outside = e["outside_tolerance_s"]
        share = f" ({100 * outside / drive.duration_s:.2f} %)" if outside >= 0.05 else ""
        per_min = s["pedal"]["switches_per_min"]
        ts = np.asarray(result.timeseries)
        full = float(np.count_nonzero(ts[:, COLUMNS.index("alpha")] >= FULL_PEDAL)) * float(ts[1, 0] - ts[0, 0])
        rows.append([name, f"{s['distance_km']:.3f} / {table_km:.3f} ({100 * (s['distance_km'] / table_km - 1):+.2f} %)".replace("-", "−"),
                     f"{outside:.1f} s{share}", f"{per_min:.1f}" + (" (not ≤ 5)" if per_min > 5 else ""),
                     f"{e['max_abs']:.1f} km/h", f"{full:.1f} s"])
    return _table(["cycle", "distance (km) / table", "outside the band", "switches/min", "max speed error",
                   f"pedal ≥ {FULL_PEDAL:g}"], rows)


def wltc_figures() -> str:
    rows = []
    for label, driver, regen in [("conventional PI, REG3 (as fig. 9)", "pi", "reg3"),
                                 ("conventional PI, off (as fig. 10)", "pi", "off"),
                                 ("rule-based look-ahead, REG3 (as fig. 21)", "lookahead", "reg3")]:
        s, nedc = summary(driver, regen, cycle="wltc3b"), summary(driver, regen, t_to=100.0)
        rows.append([label, str(s["pedal"]["switches"]), f"{s['pedal']['switches_per_min']:.1f}",
                     f"{s['speed_error_kmh']['rms']:.2f} km/h", f"{s['speed_error_kmh']['outside_tolerance_s']:.1f} s",
                     f"{nedc['pedal']['switches']} switches"])
    return _table(["driver, regeneration", "pedal switches", "per min", "speed RMS", "outside band",
                   "NEDC 0–100 s (above)"], rows)


BALANCED_REPEATS = {"nedc": 5, "wltc3b": 3}      # cycles in series for a SoC-balanced last one


def table3_extended() -> str:
    from isg_hil.studies.optimal import fuel_bound

    labels = {"base16": "base16 (1.6 L conventional)", "base13": "base13 (1.3 L, hybrid functions off)",
              "stopstart": "stop-start", "rule": "rule-based torque split (the paper's HCU)", "ecms": "ECMS HCU",
              "dp": "DP bound (no causal HCU can beat it)"}
    fuel = {}
    for cycle, repeats in BALANCED_REPEATS.items():
        for key in labels:
            if key == "dp":
                bound = fuel_bound(cycle)
                fuel[key, cycle] = bound.l_per_100km, float(bound.soc[-1] - bound.soc[0])
                continue
            variant, strategy = (key, None) if key in ("base16", "base13", "stopstart") else ("torquesplit", key)
            n = repeats if variant == "torquesplit" else 1
            s = summary(variant=variant, repeat=n, cycle=cycle, strategy=strategy)
            fuel[key, cycle] = s["fuel"]["last_cycle_l_per_100km"], s["soc"]["last_cycle_delta"]
    rows = []
    for key, label in labels.items():
        cells = [label]
        for cycle in BALANCED_REPEATS:
            value, dsoc = fuel[key, cycle]
            base = fuel["base16", cycle][0]
            cells += [f"{value:.3f}", "–" if key == "base16" else f"{100 * (1 - value / base):.1f} %",
                      f"{dsoc:+.4f}".replace("-", "−")]
        rows.append(cells)
    return _table(["variant", "NEDC L/100 km", "vs base16", "ΔSoC", "WLTC L/100 km", "vs base16", "ΔSoC"], rows)


def dp_replay() -> str:
    from isg_hil.studies.optimal import fuel_bound, replay

    rows = []
    for label, cycle in [("NEDC", "nedc"), ("EUDC (tested ≤ 2 %)", "eudc"), ("WLTC class 3b", "wltc3b"),
                         ("one ECE-15", "ece15")]:
        again = replay(fuel_bound(cycle))
        rows.append([label, f"{again.fuel_g:.1f}", f"{again.soc_end:.3f}", f"{again.bound_at_soc_end_g:.1f}",
                     f"{again.gap_pct:.2f} %".replace("-", "−")])
    return _table(["cycle", "replay (g)", "SoC at the end", "DP to that SoC (g)", "replay above the DP"], rows)


TABLES = {"pedal_oscillation": pedal_oscillation, "whole_nedc": whole_nedc, "table1": table1, "figure7": figure7,
          "table3": table3, "lookahead_best": lookahead_best, "new_cycles": new_cycles, "wltc_figures": wltc_figures,
          "table3_extended": table3_extended, "dp_replay": dp_replay}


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
