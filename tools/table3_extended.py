"""Table 3 extended (docs/results.md): fuel of base16, base13, stop-start, the rule-based torque split, the
ECMS HCU and the DP bound, on the NEDC and the WLTC class 3b, SoC-balanced. Prints markdown.

SoC balance: the hybrids with an HCU (rule-based, ECMS) run the cycle N times in series (NEDC 5,
WLTC 3) and report the last repeat, whose |delta SoC| is printed (<= 0.01 is required); the DP
ends at its initial SoC by construction; base16/base13/stop-start use the battery for cranking only.
"""

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions
from isg_hil.studies.optimal import fuel_bound

REPEATS = {"nedc": 5, "wltc3b": 3}


def forward(cycle, variant="torquesplit", strategy="rule"):
    cal = config.with_overrides(config.load_calibration(), {"hcu.strategy": strategy}, "table")
    n = REPEATS[cycle] if variant == "torquesplit" else 1
    s = metrics.summarise(sim.run(load_cycle(cycle, 0.01, n), cal, RunOptions(variant=variant)),
                          cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, cycle, n)
    return s["fuel"]["last_cycle_l_per_100km"], s["soc"]["last_cycle_delta"]


print("| variant | NEDC L/100 km | vs base16 | ΔSoC | WLTC L/100 km | vs base16 | ΔSoC |")
print("|---|---|---|---|---|---|---|")
rows = {}
for cycle in ("nedc", "wltc3b"):
    rows[("base16", cycle)] = forward(cycle, "base16")
    rows[("base13", cycle)] = forward(cycle, "base13")
    rows[("stopstart", cycle)] = forward(cycle, "stopstart")
    rows[("rule", cycle)] = forward(cycle)
    rows[("ecms", cycle)] = forward(cycle, strategy="ecms")
    bound = fuel_bound(cycle)
    rows[("dp", cycle)] = (bound.l_per_100km, float(bound.soc[-1] - bound.soc[0]))
labels = {"base16": "base16 (1.6 L conventional)", "base13": "base13 (1.3 L, hybrid functions off)",
          "stopstart": "stop-start", "rule": "rule-based torque split (the paper's HCU)", "ecms": "ECMS HCU",
          "dp": "DP bound (no causal HCU can beat it)"}
for key, label in labels.items():
    cells = []
    for cycle in ("nedc", "wltc3b"):
        fuel, dsoc = rows[(key, cycle)]
        base = rows[("base16", cycle)][0]
        cells += [f"{fuel:.3f}", "–" if key == "base16" else f"{100 * (1 - fuel / base):.1f} %", f"{dsoc:+.4f}"]
    print(f"| {label} | " + " | ".join(cells) + " |")
print()
for cycle in ("nedc", "wltc3b"):
    dp = rows[("dp", cycle)][0]
    print(f"{cycle}: rule-based {100 * (rows[('rule', cycle)][0] / dp - 1):.1f} % above the bound, "
          f"ECMS {100 * (rows[('ecms', cycle)][0] / dp - 1):.1f} %")
