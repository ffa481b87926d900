#!/usr/bin/env bash
# Reproduce the figures and tables of docs/results.md: runs in runs/paper/, figures in docs/figures/.
set -euo pipefail
cd "$(dirname "$0")/.."
ISG=${ISG_HIL:-.venv/bin/isg-hil}
out=runs/paper
sim() { name=$1; shift; "$ISG" simulate --quiet --out "$out/$name" "$@" >/dev/null; }
sim fig9_pi_reg3   --to 100 --driver pi --regen reg3
sim fig10_pi_off   --to 100 --driver pi --regen off
sim fig21_lookahead_reg3 --to 100
sim fig22_nedc     --repeat 5
sim table1_regen_off --regen off
sim reg1 --regen reg1
sim reg2 --regen reg2
sim base16 --variant base16
sim base13 --variant base13
sim stopstart --variant stopstart
sim nedc_torquesplit
for run in fig9_pi_reg3 fig10_pi_off fig21_lookahead_reg3; do
  "$ISG" plot "$out/$run" --out "$out/$run" >/dev/null
  cp "$out/$run/run.png" "docs/figures/$run.png"
done
"$ISG" plot "$out/nedc_torquesplit" --baseline "$out/base13" --out "$out/nedc_torquesplit" >/dev/null
cp "$out/nedc_torquesplit/operating_points.png" docs/figures/fig23_operating_points.png
# the same on the WLTC class 3b (docs/results.md, "The paper's open questions, answered")
sim wltc_pi_reg3 --cycle wltc3b --driver pi --regen reg3
sim wltc_pi_off --cycle wltc3b --driver pi --regen off
sim wltc_lookahead_reg3 --cycle wltc3b
sim wltc_base13 --cycle wltc3b --variant base13
sim wltc_torquesplit --cycle wltc3b --repeat 3
.venv/bin/python tools/wltc_efficiency.py "$out" > "$out/wltc_efficiency.txt"
"$ISG" study lookahead --out "$out/lookahead" > "$out/lookahead.txt"
cp "$out/lookahead/lookahead.png" docs/figures/lookahead_study.png
# the DP bound beside the rule-based HCU (docs/results.md, "How far the rule-based HCU is from the optimum")
"$ISG" optimal --cycle nedc --out "$out/optimal_nedc" > "$out/optimal_nedc.txt"
"$ISG" optimal --cycle wltc3b --out "$out/optimal_wltc3b" > "$out/optimal_wltc3b.txt"
cp "$out/optimal_nedc/optimal.png" docs/figures/dp_nedc.png
# every table of docs/results.md between its markers (the look-ahead study, Table 3 extended and the DP replay included)
.venv/bin/python -m isg_hil.studies.paper_tables --write docs/results.md
echo "runs in $out, figures in docs/figures, the WLTC efficiency figures in $out/wltc_efficiency.txt, the look-ahead study in $out/lookahead"
