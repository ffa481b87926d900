"""The inputs every run command shares (simulate, plant, run): calibration, options, cycle, run directory.

Checked before anything starts, so a bad value ends in one line and no half-started bench.
"""

from __future__ import annotations

import time
from pathlib import Path

from isg_hil import config, sim
from isg_hil.cycles import DriveCycle, load_cycle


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


LEARNED_FILE = "learned_hcu.toml"


def hcu_knowledge(cal: config.Calibration, spec: str | Path | None, offline: bool = False) -> config.Calibration:
    """The calibration the plant process's driver uses, given what it is told of the HCU under test.

    The look-ahead driver's feed-forward pedal travel and its thresholds (eq. 44-48) depend on the
    HCU's pedal map and its phase-1/2 regeneration torques. `spec`: `ours` (None; ecus/hcu.toml),
    `learn` (learned while driving, `driver/learning.py`, from the linear start below; `learn:FILE`
    from the tables of an HCU description, e.g. an earlier run's learned_hcu.toml: `seed_learning`),
    `linear` (nothing known: the paper's eq. 45, alpha = share of the full torque, and no
    regeneration assumed), or a TOML file with `[pedal]` (`linear = true`, or `map_alpha`,
    `map_speed_rpm`, `map_phi` as in hcu.toml) and/or `[regen]` (`speed_rpm`, `phase1_Nm`,
    `phase2_Nm`), e.g. a run's learned_hcu.toml. Only the plant process reads these fields; the HCU
    under test plans with its own. Offline (`offline`) the HCU is ours and reads the same fields,
    so only ours and learn are possible there.
    """
    if spec is None or str(spec) == "ours":
        return cal
    seed = learning_seed(spec)
    if str(spec) == "learn" or seed is not None:
        if seed is not None:
            hcu_knowledge(cal, seed)                  # the file is checked now: one line, not at the bench's start
        return config.with_overrides(cal, {"driver.learn.enabled": True}, "--hcu-knowledge learn")
    if offline:
        raise sim.SimulationError(f"--hcu-knowledge {spec}: offline the HCU is ours, so its driver knows it (ours) "
                                  "or learns it (learn, learn:FILE)")
    if str(spec) == "linear":
        zero = [0.0] * len(cal.hcu.regen.speed_rpm)
        return config.with_overrides(cal, {"driver.common.knows_pedal_map": False, "hcu.regen.phase1_Nm": zero,
                                           "hcu.regen.phase2_Nm": zero}, "--hcu-knowledge linear")
    path = Path(spec)
    raw = config.read_toml(path, sim.SimulationError, "no such HCU description (or pass ours, learn, linear)")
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


def learned_hcu(cal: config.Calibration, state) -> dict:
    """What a learning driver has learned (the plant side's state record), as an HCU description:
    the tables `hcu_knowledge` reads from a file, on the learn grid of driver.toml [learn]."""
    learn = cal.driver.learn
    na, ns, nr = len(learn.alpha), len(learn.speed_rpm), len(learn.regen_speed_rpm)
    phi = state["learned_phi"]
    regen = state["learned_regen"]
    return {"pedal": {"map_alpha": list(learn.alpha), "map_speed_rpm": list(learn.speed_rpm),
                      "map_phi": [[round(float(x), 5) for x in phi[i, :na]] for i in range(ns)]},
            "regen": {"speed_rpm": list(learn.regen_speed_rpm),
                      "phase1_Nm": [round(float(x), 3) for x in regen[0, :nr]],
                      "phase2_Nm": [round(float(x), 3) for x in regen[1, :nr]]}}


def write_learned_hcu(out: Path, cal: config.Calibration, state, source: str) -> Path:
    """OUT/learned_hcu.toml: the learned tables, which `--hcu-knowledge FILE` reads back."""
    import tomli_w

    counts = (f"# {int(state['learned_pedal_updates'])} pedal-map and {int(state['learned_regen_updates'])} "
              "regeneration observations")
    header = (f"# The HCU as the bench's driver learned it ({source}; isg-hil driver/learning.py).\n{counts}\n"
              "# Start a run from it with --hcu-knowledge FILE. Shares of T_ice^max + T_isg^max (eq. 44), N m.\n\n")
    path = out / LEARNED_FILE
    path.write_text(header + tomli_w.dumps(learned_hcu(cal, state)))
    return path


def learning_seed(spec: str | Path | None) -> Path | None:
    """FILE of `learn:FILE`, else None."""
    text = str(spec) if spec is not None else ""
    return Path(text[len("learn:"):]) if text.startswith("learn:") else None


def seed_learning(cal: config.Calibration, state, spec: str | Path | None = None) -> None:
    """Start a learning driver (`state`, the plant side's record) from the HCU description of
    `learn:FILE`, its tables evaluated on the learn grid (linear in each axis, clamped, as the
    model's maps are read); the variances stay the prior's, so the driver still learns at full pace."""
    import numpy as np

    seed = learning_seed(spec)
    if seed is None:
        return
    known = hcu_knowledge(cal, seed)
    learn, pedal, regen = cal.driver.learn, known.hcu.pedal, known.hcu.regen
    alpha = np.asarray(learn.alpha)
    for i, rpm in enumerate(learn.speed_rpm):
        if not known.driver.common.knows_pedal_map:
            row = alpha                                           # [pedal] linear = true
        else:
            rows = np.array([np.interp(alpha, pedal.map_alpha, r) for r in pedal.map_phi])
            row = np.array([np.interp(rpm, pedal.map_speed_rpm, rows[:, j]) for j in range(len(alpha))])
        state["learned_phi"][i, :len(alpha)] = row
    for phase, curve in enumerate((regen.phase1_Nm, regen.phase2_Nm)):
        state["learned_regen"][phase, :len(learn.regen_speed_rpm)] = np.interp(learn.regen_speed_rpm, regen.speed_rpm,
                                                                               curve)
