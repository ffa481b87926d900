#!/usr/bin/env bash
# The real SocketCAN path, tested for real: under a Linux kernel with vcan0 (a QEMU guest, see
# ../shared/tools/vcan-vm), `isg-hil run` on socketcan/vcan0 with our HCU as its own process, while
# `candump -L vcan0` beside it records what is on the bus; cantools must decode that capture.
# Fails (does not skip) when the VM cannot start.
set -euo pipefail
cd "$(dirname "$0")/.."
# the runner sits in ../shared next to the project; a clone elsewhere (CI) finds the workspace's copy
VM=""
for candidate in "${VCAN_VM:-}" ../shared/tools/vcan-vm/run-in-vcan-vm.sh /work/shared/tools/vcan-vm/run-in-vcan-vm.sh; do
    if [ -n "$candidate" ] && [ -x "$candidate" ]; then VM=$candidate; break; fi
done
if [ -z "$VM" ]; then
    echo "vcan-check: FAILED: no vcan VM runner (set VCAN_VM, or put ../shared/tools/vcan-vm next to the project)" >&2; exit 1
fi
OUT=runs/vcan-check
rm -rf "$OUT"; mkdir -p "$OUT"
SCALE=${VCAN_CHECK_TIME_SCALE:-0.25}   # 0.5 completed with 126 timeouts in 30 s; 0.25: none
# NEDC 9-17 s: the end of the first idle, the launch to 15 km/h in 1st and the start of its cruise
# (every message on the bus, the clutch engaging, the ISG charging), in 32 s of the guest's wall time
# the HCU may take minutes to start in the guest: `import can` alone takes 25 s there once asammdf
# (the mf4 extra) is installed, which python-can imports eagerly (6 s without); 120 s was overrun
# The model core compiled here, for a generic x86-64 (NUMBA_CPU_NAME), into a cache under $OUT that the
# guest sees at the same path: numba keys its cache by CPU name and features, and the guest's emulated
# CPU would otherwise compile it all again at 15-20x slower (the HCU then started after the 300 s).
# The guest's plant and HCU load that cache themselves; an `isg-hil compile` in the guest first only
# loaded it once more (35 s of the guest's emulated CPU).
export ISG_HIL_CACHE_DIR=$PWD/$OUT/numba NUMBA_CPU_NAME=generic
.venv/bin/isg-hil compile
set +e
"$VM" sh -c "
  candump -L vcan0 > $OUT/candump.log 2>$OUT/candump.err &
  C=\$!
  .venv/bin/python -m isg_hil.cli run --interface socketcan --channel vcan0 --cycle nedc --from 9 --to 17 \
      --time-scale $SCALE --hcu-wait 300 --trace $OUT/trace.log --out $OUT --no-ui
  R=\$?
  sleep 0.5; kill \$C
  exit \$R
"
rc=$?
set -e
if [ $rc -eq 125 ]; then
    echo "vcan-check: FAILED: the vcan VM did not start (status 125)" >&2; exit 1
fi
if [ $rc -ne 0 ]; then
    echo "vcan-check: FAILED: isg-hil run on vcan0 exited with $rc (see $OUT/hcu.log)" >&2; exit 1
fi
.venv/bin/python - "$OUT" <<'PY'
import json, subprocess, sys
out = sys.argv[1]
summary = json.load(open(f"{out}/summary.json"))
bus = summary["bus"]
assert bus["interface"] == "socketcan" and bus["channel"] == "vcan0", bus
assert summary["completed"], "the cycle did not complete"
assert bus["hcu_pid"], "no HCU process"
# the run read the HCU's DTCs over UDS on vcan0 at its end (ISO-TP through the kernel's CAN stack)
assert "dtcs" in bus.get("hcu_dtcs", {}), f"no UDS answer on vcan0: {bus.get('hcu_dtcs')}"
lines = open(f"{out}/candump.log").read().splitlines()
assert lines, "candump captured nothing"
done = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", "dbc/isg_hybrid.dbc"],
                      input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
decoded = [l for l in done.stdout.splitlines() if " :: " in l]
names = {l.split(" :: ")[1].split("(")[0] for l in decoded}
assert len(decoded) == len(lines), f"{len(lines) - len(decoded)} candump frames did not decode"
assert any(n.startswith("HCU_") for n in names) and "EMS_Status" in names, names
print(f"vcan-check: ok: {len(lines)} frames captured by candump on vcan0, all decoded; "
      f"{len(names)} messages; HCU pid {bus['hcu_pid']}; timeouts {bus['timeouts']}; "
      f"jitter p99 {bus['loop']['jitter_us_p99']} us at time scale {bus['time_scale']}")
PY
