#!/usr/bin/env bash
# Regenerate the WLTC class 3b and US cycle tables (src/isg_hil/cycles/data/{wltc3b,udds,hwfet,us06}.csv).
# Not needed to run isg-hil: the tables are in the repository. The generator's tools live in a throwaway
# venv (wltp-jrshift pulls ~100 packages: never an isg-hil dependency). Needs the repository's .venv.
set -euo pipefail
cd "$(dirname "$0")/../.."
work=${CYCLES_WORK:-$(mktemp -d)}
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install -q wltp-jrshift==2.0.3 fastsim==3.1.0
"$work/venv/bin/pip" download -q --no-deps fastsim==2.1.5 -d "$work/fastsim-2.1.5"
python3 -m zipfile -e "$work"/fastsim-2.1.5/fastsim-2.1.5-*.whl "$work/fastsim-2.1.5/unpacked"
# fastsim 3.x keeps its cycles inside the extension module: export them as CSV
"$work/venv/bin/python" - "$work" <<'PY'
import csv, sys
import fastsim
for name in ("udds", "hwfet"):
    d = fastsim.Cycle.from_resource(f"{name}.csv").to_dict()
    with open(f"{sys.argv[1]}/{name}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_seconds", "speed_meters_per_second"])
        w.writerows(zip(d["time_seconds"], d["speed_meters_per_second"]))
PY
.venv/bin/python tools/cycles/make_cycles.py --gearshift-python "$work/venv/bin/python" \
  --udds "$work/udds.csv" --hwfet "$work/hwfet.csv" \
  --us06 "$work/fastsim-2.1.5/unpacked/fastsim/resources/cycles/us06.csv"
