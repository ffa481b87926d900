#!/usr/bin/env bash
# Reproduce the README's figures and tables: runs in runs/paper/, figures in docs/figures/.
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
echo "runs in $out, figures in docs/figures"
