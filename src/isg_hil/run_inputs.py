"""The inputs every run command shares (simulate, plant, run): calibration, options, cycle, run directory.

Checked before anything starts, so a bad value ends in one line and no half-started bench.
"""

from __future__ import annotations

import time
from pathlib import Path

from isg_hil import config, sim
from isg_hil.cycles import DriveCycle, load_cycle


STRATEGIES = config.choices_of(config.Hcu, "strategy")


def add_strategy_option(p) -> None:
    p.add_argument("--strategy", default=None, choices=STRATEGIES,
                   help="the HCU's torque split: rule (eq. 9-12) or ecms (default: hcu.toml's strategy)")


def with_strategy(cal: config.Calibration, strategy: str | None) -> config.Calibration:
    """The calibration with `hcu.strategy` set by --strategy (unchanged for None)."""
    return cal if strategy is None else config.with_overrides(cal, {"hcu.strategy": strategy}, "--strategy")


def prepare_run(args) -> tuple[config.Calibration, sim.RunOptions, DriveCycle, Path]:
    cal = with_strategy(config.load_calibration(args.ecus), getattr(args, "strategy", None))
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


# --- what the bench's driver assumes about the HCU under test ---------------------------------
HCU_KNOWLEDGE_KEYS = {"pedal": ("linear", "map_alpha", "map_speed_rpm", "map_phi"),
                      "regen": ("speed_rpm", "phase1_Nm", "phase2_Nm")}


def hcu_knowledge(cal: config.Calibration, spec: str | Path | None) -> config.Calibration:
    """The calibration the plant process's driver uses, given what it is told of the HCU under test.

    The look-ahead driver's feed-forward pedal travel and its thresholds (eq. 44-48) depend on the
    HCU's pedal map and its phase-1/2 regeneration torques. `spec`: `ours` (None; ecus/hcu.toml),
    `linear` (nothing known: the paper's eq. 45, alpha = share of the full torque, and no
    regeneration assumed), or a TOML file with `[pedal]` (`linear = true`, or `map_alpha`,
    `map_speed_rpm`, `map_phi` as in hcu.toml) and/or `[regen]` (`speed_rpm`, `phase1_Nm`,
    `phase2_Nm`). Only the plant process reads these fields; the HCU under test plans with its own.
    """
    if spec is None or str(spec) == "ours":
        return cal
    if str(spec) == "linear":
        zero = [0.0] * len(cal.hcu.regen.speed_rpm)
        return config.with_overrides(cal, {"driver.common.knows_pedal_map": False, "hcu.regen.phase1_Nm": zero,
                                           "hcu.regen.phase2_Nm": zero}, "--hcu-knowledge linear")
    path = Path(spec)
    raw = config.read_toml(path, sim.SimulationError, "no such HCU description (or pass ours, linear)")
    overrides: dict = {}
    for table, values in raw.items():
        if table not in HCU_KNOWLEDGE_KEYS or not isinstance(values, dict):
            raise sim.SimulationError(f"{path}: '{table}': an HCU description has only [pedal] and [regen] tables")
        for key, value in values.items():
            if key not in HCU_KNOWLEDGE_KEYS[table]:
                raise sim.SimulationError(f"{path}: [{table}] {key}: not part of an HCU description "
                                          f"(known: {', '.join(HCU_KNOWLEDGE_KEYS[table])})")
            if key == "linear":
                if not isinstance(value, bool):
                    raise sim.SimulationError(f"{path}: [pedal] linear: must be true or false")
                overrides["driver.common.knows_pedal_map"] = not value
            else:
                overrides[f"hcu.{table}.{key}"] = value
    try:
        return config.with_overrides(cal, overrides, str(path))
    except config.ConfigError as exc:
        raise sim.SimulationError(str(exc)) from None
