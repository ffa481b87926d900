"""Print the README's WLTC tables (figures 9/10/21 switch counts, Table 3) from the runs that
tools/paper_figures.sh made in runs/paper/ (one markdown table each)."""

import json
import sys
from pathlib import Path

runs = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/paper")


def summary(name: str) -> dict:
    return json.loads((runs / name / "summary.json").read_text())


print("| driver, regeneration (whole WLTC class 3b) | pedal switches | per min | speed RMS | outside band | NEDC 0-100 s |")
print("|---|---|---|---|---|---|")
for name, label, nedc in [("wltc_pi_reg3", "conventional PI, REG3 (as fig. 9)", "fig9_pi_reg3"),
                          ("wltc_pi_off", "conventional PI, off (as fig. 10)", "fig10_pi_off"),
                          ("wltc_lookahead_reg3", "rule-based look-ahead, REG3 (as fig. 21)", "fig21_lookahead_reg3")]:
    s, n = summary(name), summary(nedc)
    print(f"| {label} | {s['pedal']['switches']} | {s['pedal']['switches_per_min']:.1f} | "
          f"{s['speed_error_kmh']['rms']:.2f} km/h | {s['speed_error_kmh']['outside_tolerance_s']:.1f} s | "
          f"{n['pedal']['switches']} switches |")
print()
print("| variant | WLTC L/100 km | improvement | SoC start → end | NEDC L/100 km | NEDC improvement |")
print("|---|---|---|---|---|---|")
base = summary("wltc_base16")["fuel"]["last_cycle_l_per_100km"]
nedc_base = summary("base16")["fuel"]["l_per_100km"]
for wltc, nedc, label, key in [("wltc_base16", "base16", "base16 (1.6 L conventional)", "l_per_100km"),
                               ("wltc_base13", "base13", "base13 (1.3 L, hybrid functions off)", "l_per_100km"),
                               ("wltc_stopstart", "stopstart", "stopstart", "l_per_100km"),
                               ("wltc_torquesplit", "fig22_nedc", "torquesplit (last of three WLTCs / five NEDCs)",
                                "last_cycle_l_per_100km")]:
    s, n = summary(wltc), summary(nedc)
    fuel, nedc_fuel = s["fuel"][key], n["fuel"][key]
    soc = s["soc"]
    start = soc["end"] - soc["last_cycle_delta"] if key == "last_cycle_l_per_100km" else soc["start"]
    gain = "–" if wltc == "wltc_base16" else f"{100 * (1 - fuel / base):.1f} %"
    nedc_gain = "–" if wltc == "wltc_base16" else f"{100 * (1 - nedc_fuel / nedc_base):.1f} %"
    print(f"| {label} | {fuel:.2f} | {gain} | {start:.3f} → {soc['end']:.3f} | {nedc_fuel:.2f} | {nedc_gain} |")
