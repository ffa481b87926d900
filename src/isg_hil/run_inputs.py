"""The inputs every run command shares (simulate, plant, run): calibration, options, cycle, run directory.

Checked before anything starts, so a bad value ends in one line and no half-started bench.
"""

from __future__ import annotations

import time
from pathlib import Path

from isg_hil import config, sim
from isg_hil.cycles import DriveCycle, load_cycle


def prepare_run(args) -> tuple[config.Calibration, sim.RunOptions, DriveCycle, Path]:
    cal = config.load_calibration(args.ecus)
    if args.soc is not None and not cal.bms.soc_hard_min < args.soc < cal.bms.soc_hard_max:
        raise sim.SimulationError(f"--soc {args.soc:g} must lie inside the battery's hard limits "
                                  f"({cal.bms.soc_hard_min:g}, {cal.bms.soc_hard_max:g})")
    opts = sim.RunOptions(driver=args.driver, regen=args.regen, variant=args.variant, dt=args.dt, soc_initial=args.soc)
    cycle = load_cycle(args.cycle, opts.cycle_s, args.repeat, args.t_from, args.t_to)
    out = args.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise sim.SimulationError(f"cannot create run directory {out}: {exc.strerror}") from None
    return cal, opts, cycle, out
