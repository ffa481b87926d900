"""The records the model core computes on: numpy structured dtypes, which numba reads and writes
by field name; the same code run as plain Python gets `PythonRecord`s with the same fields.

- `PARAMS`, one run's parameters, is derived from the calibration schema (`config.py`): every leaf
  of every `ecus/*.toml` table is a field named by its dotted key with "_" (`vehicle.mass_kg` ->
  `vehicle_mass_kg`, `hcu.soc.k_low` -> `hcu_soc_k_low`); a key ending in `_rpm` is stored in rad/s
  as `..._rad_s`; a list is a fixed-size array with its length in `<name>_n`; a choice is the index
  of its value; the variant's engine table (`ems.engine_1300` or `ems.engine_1600`) is `engine_*`.
  Then the run options (`OPTION_FIELDS`) and the values the model derives once per run
  (`DERIVED_FIELDS`, filled by `loop.derive`; `sim.Records` builds all of a run's records).
- `STATUS` and `COMMANDS` are the fields of `signals.VehicleStatus` and `signals.HcuCommands`,
  which the DBC maps onto frames, in the same order.
- `STATE` is the state of the plant side (plant, driver, EMS, MCU, TCU, BMS) and `HCU_STATE` the
  HCU's own.
"""

from __future__ import annotations

import dataclasses
import typing
from types import SimpleNamespace

import numpy as np

from isg_hil import config, jit
from isg_hil.options import VARIANTS, DriverModel, RegenMode, RunOptions, check_options
from isg_hil.signals import ClutchState, EngineState, HcuCommands, VehicleStatus
from isg_hil.units import RPM

MAX_POINTS = 32          # breakpoints of a curve (and entries of a list)
MAX_ROWS = 16            # rows and columns of a 2-D map (the pedal map's speeds and travels)
MAX_GEARS = 8
MAX_HISTORY = 1024       # controller cycles of the look-ahead driver's past speeds (t_ad / cycle + 1)
MAX_DELAY = 1024         # controller cycles of the driver's perception dead time + 1
SEEN = 4                 # cycles of the pedal and engine speed a learning driver remembers (answer delay + 2)
MAX_ORACLE = 4096        # steps of an oracle HCU's torque table (a WLTC at 1 s)
ELINE_POINTS = 60        # speeds at which the E-line is derived


def _schema_fields(cls, prefix: str) -> list:
    """(record field, dtype, dotted key, kind) of every leaf of a calibration dataclass."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind, key, name = hints[f.name], prefix + f.name, (prefix + f.name).replace(".", "_")
        if dataclasses.is_dataclass(kind):
            if kind is config.Engine:
                continue                                  # the variant's engine: `engine_*` below
            out += _schema_fields(kind, key + ".")
        elif f.metadata.get("matrix"):
            out.append((name, ("f8", (MAX_ROWS, MAX_ROWS)), key, "matrix"))
        elif kind is list:
            name = name[:-4] + "_rad_s" if name.endswith("_rpm") else name
            out += [(name, ("f8", (MAX_POINTS,)), key, "list"), (name + "_n", ("i8",), key, "count")]
        elif f.metadata.get("bool"):
            out.append((name, ("b1",), key, "bool"))
        elif "choices" in f.metadata:
            out.append((name, ("i8",), key, "choice"))
        else:
            name = name[:-4] + "_rad_s" if name.endswith("_rpm") else name
            out.append((name, ("f8",), key, "number"))
    return out


CALIBRATION_FIELDS = [entry for part, cls in config.FILES.items() for entry in _schema_fields(cls, part + ".")]
ENGINE_FIELDS = _schema_fields(config.Engine, "engine.")

OPTION_FIELDS = [
    ("cycle_s", "f8"), ("dt", "f8"), ("steps", "i8"), ("log_every", "i8"),
    ("driver", "i8"), ("regen", "i8"),                       # DriverModel, RegenMode
    ("has_isg", "b1"), ("stop_start", "b1"), ("torque_split", "b1"),
    ("soc_initial", "f8"),
    # controller cycles between the status the HCU answered and the cycle its commands are applied
    # (0 offline, 1 on the bus): whose pedal a learning driver pairs with the HCU's answer
    ("answer_delay", "i8"),
    # the oracle HCU's ISG torque over time (`sim.run(oracle=...)`, the DP's replay): n = 0 is off
    ("oracle_n", "i8"), ("oracle_step_s", "f8"), ("oracle_isg", "f8", (MAX_ORACLE,)),
]

DERIVED_FIELDS = [
    ("mass_v", "f8"), ("air_k", "f8"), ("roll_force", "f8"), ("J_e", "f8"),      # eq. 1-3
    ("gears", "i8"), ("speed_ratio", "f8", (MAX_GEARS + 1,)), ("m_star", "f8", (MAX_GEARS + 1,)),   # r_v, eq. 15
    ("eline_n", "i8"), ("eline_x", "f8", (ELINE_POINTS,)), ("eline_y", "f8", (ELINE_POINTS,)),       # figure 5b
    ("capacity_J", "f8"),                                                          # C_batt (eq. 8)
    ("lag_gain", "f8"), ("delay_len", "i8"), ("n_ad", "i8"),                      # the driver's lags, t_ad
    ("clutch_open_step", "f8"), ("dod_top", "f8"),
]


def _dtype(fields) -> np.dtype:
    return np.dtype([(name, *spec) if isinstance(spec, tuple) else (name, spec) for name, spec in fields], align=True)


PARAMS = _dtype([(n, d) for n, d, _, _ in CALIBRATION_FIELDS + ENGINE_FIELDS]
                + [(f[0], f[1] if len(f) == 2 else (f[1], f[2])) for f in OPTION_FIELDS + DERIVED_FIELDS])

_KINDS = {bool: "b1", int: "i8", float: "f8"}


def dtype_of(cls) -> np.dtype:
    """The record of a signals dataclass: one field per dataclass field, in order."""
    hints = typing.get_type_hints(cls)
    return np.dtype([(f.name, _KINDS[hints[f.name]]) for f in dataclasses.fields(cls)], align=True)


STATUS = dtype_of(VehicleStatus)
COMMANDS = dtype_of(HcuCommands)

HCU_STATE = np.dtype([("engine_wanted", "b1"), ("run_time", "f8"), ("cycles", "i8")], align=True)


def _scalars(kind: str, names: str) -> list:
    return [(n, kind) for n in names.split()]


STATE = np.dtype(
    # plant (eq. 1-8) and its integrals
    _scalars("f8", "omega v soc clutch_torque slip fuel_kg distance_m")
    + _scalars("b1", "stuck")
    + _scalars("f8", "e_air e_roll e_engine_loss e_mech_brake e_regen e_clutch_slip e_isg_motoring e_isg_generating")
    # the actuators of this controller cycle, held over its plant steps
    + _scalars("f8", "act_combustion_torque act_fuel_per_joule act_isg_torque act_clutch_torque act_brake_force")
    + _scalars("i8", "act_gear")
    + _scalars("b1", "act_isg_regen")
    # driver: pedals (after the lag), state, integrator, past speeds, perception buffer
    + _scalars("f8", "alpha beta lag_alpha lag_beta integral")
    + _scalars("i8", "driver_state base_state correction history_head history_count delay_head delay_count")
    + [("history", "f8", (MAX_HISTORY,)), ("delayed", "f8", (MAX_DELAY,))]
    + _scalars("i8", "gear_select")
    + _scalars("b1", "clutch_open")
    # what the driver learns of the HCU (`driver/learning.py`): the pedal map on the learn grid,
    # [speed row, travel], and the phase 1/2 regeneration torques, each value with its variance;
    # the last cycles' pedal, engine speed and brake switch as the HCU saw them; the HCU's commands
    # valid (not the ECUs' safe substitutes) this cycle
    + [("learned_phi", "f8", (MAX_ROWS, MAX_ROWS)), ("learned_phi_var", "f8", (MAX_ROWS, MAX_ROWS)),
       ("learned_regen", "f8", (2, MAX_POINTS)), ("learned_regen_var", "f8", (2, MAX_POINTS)),
       ("seen_alpha", "f8", (SEEN,)), ("seen_omega", "f8", (SEEN,)), ("seen_coupled", "i8", (SEEN,)),
       ("seen_switch", "i8", (SEEN,))]
    + _scalars("i8", "seen_count learned_pedal_updates learned_regen_updates")
    + _scalars("b1", "commands_valid")
    # EMS, MCU, TCU, BMS
    + _scalars("i8", "engine_state stalls gear clutch_state")
    + _scalars("f8", "idle_integral combustion_torque brake_torque fuel_rate fuel_per_joule isg_torque")
    + _scalars("f8", "motor_limit generator_limit charge_limit discharge_limit")
    + _scalars("f8", "clutch_demand slip_integral bms_voltage bms_current")
    + _scalars("b1", "contactor_closed bms_fault_open")
    # the run's figures for a sweep's row
    + _scalars("f8", "error_squares outside_cycles")
    + _scalars("i8", "pedal_class switches cycles_done"),
    align=True)


def unsupported(cal: config.Calibration, opts: RunOptions) -> str | None:
    """Why this calibration does not fit the records' fixed sizes, or None."""
    la, common = cal.driver.lookahead, cal.driver.common
    if len(cal.tcu.gear_ratios) > MAX_GEARS:
        return f"more than {MAX_GEARS} gears"
    if int(round(la.lookahead_time_s / opts.cycle_s)) + 1 > MAX_HISTORY:
        return f"a look-ahead time above {(MAX_HISTORY - 1) * opts.cycle_s:g} s"
    if int(round(common.reaction_delay_s / opts.cycle_s)) + 1 > MAX_DELAY:
        return f"a reaction delay above {(MAX_DELAY - 1) * opts.cycle_s:g} s"
    learn = cal.driver.learn
    if max(len(learn.alpha), len(learn.speed_rpm)) > MAX_ROWS:
        return f"a learned pedal map larger than {MAX_ROWS} x {MAX_ROWS} (driver.learn.alpha, speed_rpm)"
    for name, dtype, key, kind in CALIBRATION_FIELDS + ENGINE_FIELDS:
        if kind in ("list", "matrix"):
            sources = ([cal.ems.engine_1300, cal.ems.engine_1600] if key.startswith("engine.")
                       else [cal])
            for source in sources:
                value = _leaf(SimpleNamespace(engine=source) if key.startswith("engine.") else source, key)
                rows = value if kind == "matrix" else [value]
                if len(rows) > dtype[1][0] or max(len(row) for row in rows) > dtype[1][-1]:
                    return f"'{key}' has more values than the model's records hold ({dtype[1]})"
    return None


def _leaf(cal, key: str):
    value = cal
    for part in key.split("."):
        value = getattr(value, part)
    return value


def _fill(p, fields, source, choices_of) -> None:
    for name, _, key, kind in fields:
        value = _leaf(source, key)
        if kind == "list":
            factor = RPM if key.endswith("_rpm") else 1.0
            p[name][:len(value)] = [x * factor for x in value]
        elif kind == "count":
            p[name] = len(value)
        elif kind == "matrix":
            for i, row in enumerate(value):
                p[name][i, :len(row)] = row
        elif kind == "choice":
            p[name] = choices_of(key).index(value)
        else:
            p[name] = value * RPM if key.endswith("_rpm") else value


def _choices_of(key: str) -> tuple:
    """The choices of a calibration key's field (`config._choice`)."""
    node = config.Calibration
    for part in key.split(".")[:-1]:
        node = typing.get_type_hints(node)[part]
    return {f.name: f for f in dataclasses.fields(node)}[key.split(".")[-1]].metadata["choices"]


CHOICES = {key: _choices_of(key) for _, _, key, kind in CALIBRATION_FIELDS if kind == "choice"}


def parameters(cal: config.Calibration, opts: RunOptions) -> np.ndarray:
    """The parameter record of one run (a one-element record array): the calibration and the
    options; its `DERIVED_FIELDS` are zero until `loop.derive` fills them (`sim.Records.of` does)."""
    check_options(opts)
    why = unsupported(cal, opts)
    if why:
        raise config.ConfigError(f"the calibration does not fit the model's records: {why}")
    variant = VARIANTS[opts.variant]
    params = new(PARAMS)
    p = params[0]
    _fill(p, CALIBRATION_FIELDS, cal, CHOICES.__getitem__)
    _fill(p, ENGINE_FIELDS, SimpleNamespace(engine=getattr(cal.ems, variant.engine)), None)
    p["cycle_s"], p["dt"] = opts.cycle_s, opts.dt
    p["steps"] = int(round(opts.cycle_s / opts.dt))
    p["log_every"] = max(1, int(round(opts.log_every_s / opts.cycle_s)))
    p["driver"] = DriverModel[opts.driver.upper()]
    p["regen"] = RegenMode[variant.effective_regen(opts.regen).upper()]
    p["has_isg"], p["stop_start"], p["torque_split"] = variant.has_isg, variant.stop_start, variant.torque_split
    p["soc_initial"] = cal.bms.soc_initial if opts.soc_initial is None else opts.soc_initial
    return params


class PythonRecord:
    """A record for the plain-Python model: its fields as attributes of a plain object (a numpy
    record's attribute costs 1.6 us; this one 30 ns), subarrays as numpy arrays."""

    def __init__(self, dtype: np.dtype):
        object.__setattr__(self, "_names", dtype.names)
        for name in dtype.names:
            field_type = dtype.fields[name][0]
            if field_type.shape:
                value = np.zeros(field_type.shape, dtype=field_type.base)
            else:
                value = field_type.type(0).item()
            object.__setattr__(self, name, value)

    def __getitem__(self, name: str):
        return getattr(self, name)

    def __setitem__(self, name: str, value) -> None:
        target = getattr(self, name)
        if isinstance(target, np.ndarray):
            target[...] = value
        else:
            setattr(self, name, type(target)(value))

    def tolist(self) -> tuple:
        return tuple(getattr(self, name) for name in self._names)


class PythonRecords:
    """What `new` gives the plain-Python model in place of a one-element structured array."""

    def __init__(self, dtype: np.dtype):
        self.dtype = dtype
        self._record = PythonRecord(dtype)

    def __getitem__(self, index: int) -> PythonRecord:
        if index != 0:
            raise IndexError(index)
        return self._record

    def __setitem__(self, index: int, values: tuple) -> None:
        for name, value in zip(self.dtype.names, values):
            self._record[name] = value

    def __len__(self) -> int:
        return 1


def new(dtype: np.dtype):
    """A one-element record array of `dtype`, zeroed: a plain structured array for the compiled model
    (numba dispatches on it in 0.5 us, on a recarray in 4 us), a `PythonRecords` for the plain-Python
    model. Python code outside the model reads and writes fields by item (`state[0]["soc"]`), which
    works on both."""
    return np.zeros(1, dtype=dtype) if jit.ENABLED else PythonRecords(dtype)


def initial_state(params: np.ndarray) -> np.ndarray:
    """The plant side at t = 0: engine idling, car at rest, clutch locked in neutral, brake held."""
    from isg_hil.driver.base import H3

    p = params[0]
    state = new(STATE)
    s = state[0]
    s["omega"], s["soc"] = p["ems_idle_speed_rad_s"], p["soc_initial"]
    s["driver_state"], s["base_state"] = H3, H3
    s["engine_state"], s["contactor_closed"] = EngineState.RUNNING, True
    s["clutch_demand"], s["clutch_state"] = p["tcu_clutch_torque_max_Nm"], ClutchState.LOCKED
    s["bms_voltage"] = p["bms_voltage_nominal_V"] + p["bms_voltage_per_soc_V"] * (s["soc"] - p["bms_soc_initial"])
    s["pedal_class"] = -1
    s["commands_valid"] = True
    # the learning driver's prior: the paper's linear pedal (eq. 45), no regeneration
    na, ns = p["driver_learn_alpha_n"], p["driver_learn_speed_rad_s_n"]
    for i in range(ns):
        s["learned_phi"][i, :na] = p["driver_learn_alpha"][:na]
    s["learned_phi_var"][:ns, :na] = p["driver_learn_share_prior_sd"] ** 2
    s["learned_regen_var"][:, :p["driver_learn_regen_speed_rad_s_n"]] = p["driver_learn_regen_prior_sd_Nm"] ** 2
    return state


def initial_hcu_state() -> np.ndarray:
    hcu = new(HCU_STATE)
    hcu[0]["engine_wanted"] = True
    return hcu


def as_dataclass(record, cls):
    """The dataclass of a STATUS or COMMANDS record element (plain Python values)."""
    return cls(*record.tolist())


