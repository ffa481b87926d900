"""Runs of the model: its records (`Records`), the offline closed loop (`run`: driver, HCU,
plant-side ECUs and plant in one process, no bus, no clock, as fast as the CPU allows), a sweep
point's row (`summary_row`), and our HCU for the HCU process (`Hcu`). All of them call
`loop`, compiled by numba unless `NUMBA_DISABLE_JIT=1`. A run is cut into chunks of cycles, for
progress and Ctrl-C between them; after each chunk the state is checked to be finite (the
compiled code divides without raising, `jit`)."""

from __future__ import annotations

import operator
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from isg_hil import config, jit, loop, records
from isg_hil.cycles import DriveCycle, load_cycle
from isg_hil.driver.scripted import NO_SCRIPT
from isg_hil.options import VARIANTS, RunOptions, SimulationError, check_options
from isg_hil.signals import HcuCommands, VehicleStatus

TIMESERIES_COLUMNS = (
    "t_s", "v_target_kmh", "v_kmh", "alpha", "beta", "driver_state", "gear", "engine_speed_rpm",
    "engine_torque_Nm", "isg_speed_rpm", "isg_torque_Nm", "clutch_torque_Nm", "clutch_slip_rad_s",
    "brake_force_N", "soc", "fuel_rate_g_s", "engine_state",
)
INT_COLUMNS = [TIMESERIES_COLUMNS.index(name) for name in ("driver_state", "gear", "engine_state")]
ENERGY_FIELDS = {"air": "e_air", "roll": "e_roll", "engine_loss": "e_engine_loss", "mech_brake": "e_mech_brake",
                 "regen": "e_regen", "clutch_slip": "e_clutch_slip", "isg_motoring": "e_isg_motoring",
                 "isg_generating": "e_isg_generating"}
CHUNK_CYCLES = 2000            # cycles per call: progress and Ctrl-C between calls
ROW_CHUNK_CYCLES = 200_000     # the same for a sweep variant (no progress; Ctrl-C a few times a second)
NO_BAND = np.zeros(0)

assert len(TIMESERIES_COLUMNS) == loop.ROW_COLUMNS


@dataclass
class RunResult:
    cycle: DriveCycle
    options: RunOptions
    cycle_s: float
    v_target: np.ndarray            # per controller cycle
    v: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    soc: np.ndarray
    engine_on: np.ndarray
    fuel_g: np.ndarray              # cumulative, per controller cycle
    distance_m_log: np.ndarray      # cumulative, per controller cycle
    timeseries: list = field(default_factory=list)
    energy_J: dict = field(default_factory=dict)
    fuel_kg: float = 0.0
    distance_m: float = 0.0
    wall_s: float = 0.0
    stalls: int = 0
    regen_effective: str = "off"
    loop: str = jit.LOOP            # "compiled" or "python": what ran the model
    state: object = None            # the plant side's state record at the end (`records.STATE`)


def check_cycle_sampling(cycle: DriveCycle, opts: RunOptions) -> None:
    if abs(cycle.dt - opts.cycle_s) > 1e-12:
        raise SimulationError(f"the cycle is sampled every {cycle.dt:g} s, the controllers run every {opts.cycle_s:g} s")


def cycle_arrays(cycle: DriveCycle):
    """(target speed, gear, clutch open, gear change) of a `DriveCycle`, as the loop takes them."""
    return (np.ascontiguousarray(cycle.speed_m_s, dtype=np.float64), np.ascontiguousarray(cycle.gear, dtype=np.int64),
            np.ascontiguousarray(cycle.clutch_open, dtype=np.bool_),
            np.ascontiguousarray(cycle.gear_change, dtype=np.bool_))


@dataclass
class Records:
    """The records of one run (each a one-element record array): the parameters with their derived
    values (`loop.derive`) and the initial states."""

    params: np.ndarray
    state: np.ndarray
    status: np.ndarray
    hcu: np.ndarray
    commands: np.ndarray

    @classmethod
    def of(cls, cal: config.Calibration, opts: RunOptions) -> "Records":
        try:
            params = records.parameters(cal, opts)
        except config.ConfigError as exc:
            raise SimulationError(str(exc)) from None
        loop.derive(params)
        return cls(params, records.initial_state(params), records.new(records.STATUS), records.initial_hcu_state(),
                   records.new(records.COMMANDS))


def check_finite(state, cycle_s: float) -> None:
    """Stop at the first non-finite state (the compiled loop divides without raising)."""
    values = [float(state[name]) for name in ("omega", "v", "soc", "fuel_kg", "alpha", "beta")]
    if not all(np.isfinite(values)):
        t = int(state["cycles_done"]) * cycle_s
        raise SimulationError(f"the closed loop reached a non-finite state by t = {t:.2f} s (a calibration value "
                              "that divides by zero?); NUMBA_DISABLE_JIT=1 runs it as Python, which names the operation")


def timeseries_of(rows: np.ndarray) -> list:
    """The 20 Hz rows as tuples, with the integer columns as int."""
    columns = rows.T.tolist()
    for j in INT_COLUMNS:
        columns[j] = [int(x) for x in columns[j]]
    return list(zip(*columns))


def result_of(cycle: DriveCycle, opts: RunOptions, s, log: np.ndarray, rows: np.ndarray, wall_s: float) -> RunResult:
    """The `RunResult` of the first `s.cycles_done` cycles of a run."""
    n = int(s["cycles_done"])
    if n < len(cycle.speed_m_s):
        cycle = cycle.truncated(n)
        log, rows = log[:n], rows[:(n - 1) // int(round(opts.log_every_s / opts.cycle_s)) + 1 if n else 0]
    return RunResult(cycle, opts, opts.cycle_s, cycle.speed_m_s.copy(), log[:, 0].copy(), log[:, 1].copy(),
                     log[:, 2].copy(), log[:, 3].copy(), log[:, 4].astype(bool), log[:, 5] * 1000.0,
                     log[:, 6].copy(), timeseries_of(rows), {key: float(s[f]) for key, f in ENERGY_FIELDS.items()},
                     float(s["fuel_kg"]), float(s["distance_m"]), wall_s, int(s["stalls"]),
                     VARIANTS[opts.variant].effective_regen(opts.regen), state=s)


def log_arrays(n: int, opts: RunOptions) -> tuple[np.ndarray, np.ndarray]:
    """The per-cycle log and the timeseries rows of an n-cycle run."""
    log_every = max(1, int(round(opts.log_every_s / opts.cycle_s)))
    return np.zeros((n, loop.LOG_COLUMNS)), np.zeros(((n - 1) // log_every + 1, loop.ROW_COLUMNS))


def run(cycle: DriveCycle, cal: config.Calibration, opts: RunOptions,
        progress: Callable[[float], None] | None = None, script: np.ndarray = NO_SCRIPT,
        oracle: tuple[float, np.ndarray] | None = None, plant=None,
        prepare_state: Callable | None = None) -> RunResult:
    """Drive `cycle` closed loop; `script` holds scripted pedals per cycle (`driver.scripted`);
    `oracle` = (step s, ISG torque per step) makes the HCU follow that torque (`hcu/oracle.py`);
    `plant` (an `fmu.plant_fmu.FmuPlant`) steps the plant instead of the compiled `advance`;
    `prepare_state(state)` may change the initial state record (e.g. a learning driver's start)."""
    check_cycle_sampling(cycle, opts)
    check_options(opts)
    r = Records.of(cal, opts)
    if prepare_state is not None:
        prepare_state(r.state[0])
    if oracle is not None:
        step_s, table = oracle
        if len(table) > records.MAX_ORACLE:
            raise SimulationError(f"an oracle table holds at most {records.MAX_ORACLE} steps, got {len(table)}")
        p = r.params[0]
        p["oracle_n"], p["oracle_step_s"] = len(table), step_s
        p["oracle_isg"][: len(table)] = table
    arrays = cycle_arrays(cycle)
    n = len(cycle.speed_m_s)
    log, rows = log_arrays(n, opts)
    if plant is not None:
        return _run_with_plant(cycle, opts, r, arrays, script, log, rows, plant, progress)
    # zero cycles: compiles (or loads from the disk cache) the loop before the clock starts
    loop.run_cycles(r.params, r.state, r.status, r.hcu, r.commands, *arrays, script, 0, 0, NO_BAND, NO_BAND, log, rows)
    started = time.perf_counter()
    for k in range(0, n, CHUNK_CYCLES):
        loop.run_cycles(r.params, r.state, r.status, r.hcu, r.commands, *arrays, script, k, min(k + CHUNK_CYCLES, n),
                        NO_BAND, NO_BAND, log, rows)
        check_finite(r.state[0], opts.cycle_s)
        if progress is not None:
            progress(min(k + CHUNK_CYCLES, n - 1) / max(n - 1, 1))
    return result_of(cycle, opts, r.state[0], log, rows, time.perf_counter() - started)


class PlantStepError(SimulationError):
    """The plant outside the compiled loop failed a step; `result` holds the run up to there."""

    def __init__(self, message: str, result: "RunResult"):
        super().__init__(message)
        self.result = result


def _run_with_plant(cycle, opts, r, arrays, script, log, rows, plant, progress) -> RunResult:
    """The closed loop with the plant outside it: each controller cycle compiled
    (`loop.cycle_without_plant`, the cycle `run_cycles` runs), then the cycle's plant steps by
    `plant.advance` (one FMU doStep). A failed step ends the run with what it has."""
    n = len(cycle.speed_m_s)
    steps = int(r.params[0]["steps"])
    plant.sync(r.state)                          # the FMU's initial state is the run's
    started = time.perf_counter()
    for k in range(n):
        loop.cycle_without_plant(r.params, r.state, r.status, r.hcu, r.commands, *arrays, script, k,
                                 NO_BAND, NO_BAND, log, rows)
        if k < n - 1:
            try:
                plant.advance(r.state, steps)
            except ValueError as exc:       # FmuError: one line, the run so far kept
                raise PlantStepError(str(exc), result_of(cycle, opts, r.state[0], log, rows,
                                                         time.perf_counter() - started)) from None
        if k % CHUNK_CYCLES == 0:
            check_finite(r.state[0], opts.cycle_s)
            if progress is not None:
                progress(k / max(n - 1, 1))
    return result_of(cycle, opts, r.state[0], log, rows, time.perf_counter() - started)


def summary_row(cycle: DriveCycle, cal: config.Calibration, opts: RunOptions, band) -> dict:
    """The figures of one sweep point, without the per-cycle log (`sweep.ROW_FIGURES`)."""
    r = Records.of(cal, opts)
    n = len(cycle.speed_m_s)
    arrays = cycle_arrays(cycle)
    no_log, no_rows = np.zeros((0, loop.LOG_COLUMNS)), np.zeros((0, loop.ROW_COLUMNS))
    loop.run_cycles(r.params, r.state, r.status, r.hcu, r.commands, *arrays, NO_SCRIPT, 0, 0, band[0], band[1],
                    no_log, no_rows)                 # compile (or load) before the clock starts
    started = time.perf_counter()
    for k in range(0, n, ROW_CHUNK_CYCLES):
        loop.run_cycles(r.params, r.state, r.status, r.hcu, r.commands, *arrays, NO_SCRIPT, k,
                        min(k + ROW_CHUNK_CYCLES, n), band[0], band[1], no_log, no_rows)
    wall = time.perf_counter() - started
    s = r.state[0]
    check_finite(s, opts.cycle_s)
    distance_km = float(s["distance_m"]) / 1000.0
    litres = float(s["fuel_kg"]) / cal.ems.fuel_density_kg_per_L
    return {"distance_km": distance_km, "fuel_l_per_100km": litres / (distance_km / 100.0) if distance_km > 0 else 0.0,
            "soc_end": float(s["soc"]), "regen_kJ": float(s["e_regen"]) / 1e3,
            "speed_rms_kmh": float(np.sqrt(s["error_squares"] / n)), "pedal_switches": int(s["switches"]),
            "outside_tolerance_s": float(s["outside_cycles"]) * opts.cycle_s,
            "realtime_factor": cycle.duration_s / wall if wall > 0 else 0.0}


def compile_plant_side(cal: config.Calibration, opts: RunOptions, cycle: DriveCycle, script: np.ndarray = NO_SCRIPT) -> None:
    """Compile (or load from numba's cache) the plant process's entry points on scratch records, so
    that no real-time step pays for it."""
    r = Records.of(cal, opts)
    arrays = cycle_arrays(cycle.truncated(2))
    log, rows = log_arrays(2, opts)
    loop.report_status(r.params, r.state, r.status)
    loop.plant_side_cycle(r.params, r.state, r.status, r.commands, 0, *arrays, script[:2], NO_BAND, NO_BAND, log, rows)
    loop.plant_steps(r.params, r.state, 1)


def compile_core(cal: config.Calibration) -> float:
    """Compile (or load) every entry point a run starts with: the offline loop (`run`, sweeps, studies),
    the HCU process (`Hcu`) and the plant process (`compile_plant_side`); wall seconds taken.
    Numba compiles per argument types, not values, so one variant, regen mode and strategy covers all."""
    started = time.perf_counter()
    opts = RunOptions()
    cycle = load_cycle("nedc", opts.cycle_s, t_to=1.0)
    run(cycle, cal, opts)
    Hcu(cal, opts)
    compile_plant_side(cal, opts, cycle)
    return time.perf_counter() - started


class Hcu:
    """Our HCU for a shell: `step(VehicleStatus) -> HcuCommands` through the status and commands
    records and `loop.hcu_cycle`, the `hcu_step` that `run_cycles` calls in every offline run."""

    def __init__(self, cal: config.Calibration, opts: RunOptions):
        self.cal, self.opts = cal, opts
        self.records = Records.of(cal, opts)
        self.regen_mode = VARIANTS[opts.variant].effective_regen(opts.regen)
        self._status_values = operator.attrgetter(*records.STATUS.names)
        scratch = Records.of(cal, opts)      # compile (or load) hcu_cycle now, not in the first HCU cycle
        loop.hcu_cycle(scratch.params, scratch.hcu, scratch.status, scratch.commands)

    def reset(self) -> None:
        """The state of a freshly started HCU (an ECU reset)."""
        self.records = Records.of(self.cal, self.opts)

    @property
    def core(self) -> tuple[np.ndarray, np.ndarray]:
        """The parameters and the HCU state that `loop.hcu_cycle` works on: for a shell that calls
        it inside its own compiled cycle (`shell.hcu_cycle`)."""
        return self.records.params, self.records.hcu

    def step(self, status: VehicleStatus) -> HcuCommands:
        r = self.records
        r.status[0] = self._status_values(status)
        loop.hcu_cycle(r.params, r.hcu, r.status, r.commands)
        return records.as_dataclass(r.commands[0], HcuCommands)

