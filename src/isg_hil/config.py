"""Calibration data: the `ecus/*.toml` files, checked against their physical ranges.

Every file maps onto one frozen dataclass below. A field's metadata gives its physical range
(``lo``/``hi``, inclusive) and, for lists, the required length. Any problem -- a missing file, a
TOML syntax error, a missing key, a wrong type, a value out of range, an unknown key -- raises
:class:`ConfigError` whose message is one line naming the file, the key and the problem.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from isg_hil.errors import UserError


class ConfigError(ValueError, UserError):
    """A calibration file is missing or wrong; the message is one line for the user."""


def _num(lo: float, hi: float) -> typing.Any:
    return field(metadata={"lo": lo, "hi": hi})


def _count(lo: int, hi: int) -> typing.Any:
    return field(metadata={"lo": lo, "hi": hi, "integer": True})


def choices_of(cls: type, name: str) -> tuple[str, ...]:
    """The choices of the choice field `name` of calibration dataclass `cls`."""
    return {f.name: f for f in dataclasses.fields(cls)}[name].metadata["choices"]


def _list(lo: float, hi: float, min_len: int = 2, increasing: bool = False) -> typing.Any:
    return field(metadata={"lo": lo, "hi": hi, "min_len": min_len, "increasing": increasing})


def _choice(*choices: str) -> typing.Any:
    return field(metadata={"choices": choices})


def _text(length: int) -> typing.Any:
    return field(metadata={"text": length})


@dataclass(frozen=True)
class Vehicle:
    mass_kg: float = _num(300, 5000)
    wheel_radius_m: float = _num(0.15, 0.6)
    frontal_area_m2: float = _num(0.5, 6)
    drag_coefficient: float = _num(0.1, 1.5)
    air_density_kg_m3: float = _num(0.8, 1.5)
    gravity_m_s2: float = _num(9.7, 9.9)
    rolling_coefficient: float = _num(0.003, 0.05)
    wheel_inertia_kgm2: float = _num(0, 20)
    brake_force_max_N: float = _num(1000, 60000)


@dataclass(frozen=True)
class Clutch:
    static_friction_factor: float = _num(1.0, 2.0)
    torque_max_Nm: float = _num(50, 2000)
    stick_band_rad_s: float = _num(0.01, 20)
    launch_kp_Nm_per_rad_s: float = _num(0, 100)
    launch_ki_Nm_per_rad: float = _num(0, 1000)
    lock_slip_rad_s: float = _num(0.01, 50)
    unlock_slip_factor: float = _num(1, 100)
    open_rate_Nm_s: float = _num(10, 1e6)


@dataclass(frozen=True)
class Tcu:
    gear_ratios: list = _list(0.3, 8.0, min_len=5)
    final_drive_ratio: float = _num(1.5, 8.0)
    clutch: Clutch = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Mcu:
    inertia_kgm2: float = _num(0.001, 1.0)
    power_max_W: float = _num(1000, 200000)
    torque_base_Nm: float = _num(5, 1000)
    efficiency_charge: float = _num(0.5, 1.0)
    efficiency_discharge: float = _num(0.5, 1.0)
    crank_torque_Nm: float = _num(5, 500)


@dataclass(frozen=True)
class Bms:
    capacity_Ah: float = _num(0.5, 300)
    voltage_nominal_V: float = _num(12, 1000)
    voltage_per_soc_V: float = _num(0, 200)
    resistance_ohm: float = _num(0, 5)
    charge_power_max_W: float = _num(100, 500000)
    discharge_power_max_W: float = _num(100, 500000)
    soc_hard_min: float = _num(0, 1)
    soc_hard_max: float = _num(0, 1)
    power_taper_soc: float = _num(0.001, 0.2)
    soc_initial: float = _num(0, 1)


@dataclass(frozen=True)
class Engine:
    displacement_L: float = _num(0.5, 8)
    inertia_kgm2: float = _num(0.01, 2)
    full_load_speed_rpm: list = _list(300, 10000, increasing=True)
    full_load_torque_Nm: list = _list(1, 2000)
    friction_c0_Nm: float = _num(0, 100)
    friction_c1_Nm_per_rad_s: float = _num(0, 1)
    friction_c2_Nm_per_rad2_s2: float = _num(0, 0.01)
    efficiency_speed_rpm: list = _list(300, 10000, increasing=True)
    efficiency_indicated: list = _list(0.05, 0.6)
    enrichment_knee_load: float = _num(0.3, 1.0)
    enrichment_efficiency_loss: float = _num(0, 0.5)


@dataclass(frozen=True)
class Ems:
    idle_speed_rad_s: float = _num(40, 200)
    fuel_cut_min_speed_rad_s: float = _num(40, 400)
    idle_kp_Nm_per_rad_s: float = _num(0, 50)
    idle_ki_Nm_per_rad: float = _num(0, 500)
    speed_kp_Nm_per_rad_s: float = _num(0, 50)
    firing_speed_rad_s: float = _num(10, 200)
    idle_governor_band_rad_s: float = _num(0, 200)
    eline_search_loads: float = _count(11, 1001)
    fuel_lhv_J_per_kg: float = _num(20e6, 60e6)
    fuel_density_kg_per_L: float = _num(0.6, 0.9)
    engine_1300: Engine = None  # type: ignore[assignment]
    engine_1600: Engine = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Pedal:
    released_below: float = _num(0, 0.05)
    brake_switch_above: float = _num(0, 0.1)
    map_alpha: list = _list(0, 1, increasing=True)
    map_speed_rpm: list = _list(300, 10000, increasing=True)
    map_phi: list = field(metadata={"matrix": True, "lo": 0, "hi": 1})


@dataclass(frozen=True)
class SocControl:
    low: float = _num(0, 1)
    high: float = _num(0, 1)
    k_low: float = _num(0, 1000)
    k_high: float = _num(0, 1000)
    hard_low: float = _num(0, 1)
    hard_high: float = _num(0, 1)
    dod_limit: float = _num(0.01, 1)
    dod_taper: float = _num(0.001, 0.5)


@dataclass(frozen=True)
class Regen:
    speed_rpm: list = _list(300, 10000, increasing=True)
    phase1_Nm: list = _list(0, 1000)
    phase2_Nm: list = _list(0, 1000)
    pedal_gain: float = _num(0, 5)
    ratio_min_speed_m_s: float = _num(0.01, 5)


@dataclass(frozen=True)
class StopStart:
    min_run_s: float = _num(0, 60)
    stop_speed_m_s: float = _num(0, 2)
    soc_min: float = _num(0, 1)


@dataclass(frozen=True)
class GearChange:
    sync_margin_rad_s: float = _num(0, 100)


@dataclass(frozen=True)
class Ecms:
    equivalence_factor: float = _num(0.5, 10)
    soc_target: float = _num(0.1, 0.9)
    soc_gain: float = _num(0, 1000)
    torque_points: float = _count(2, 200)


@dataclass(frozen=True)
class Hcu:
    strategy: str = _choice("rule", "ecms")
    ecms: Ecms = None  # type: ignore[assignment]
    pedal: Pedal = None  # type: ignore[assignment]
    soc: SocControl = None  # type: ignore[assignment]
    regen: Regen = None  # type: ignore[assignment]
    stop_start: StopStart = None  # type: ignore[assignment]
    gear_change: GearChange = None  # type: ignore[assignment]


@dataclass(frozen=True)
class ConventionalPi:
    kp_per_m_s: float = _num(0, 10)
    ki_per_m: float = _num(0, 10)


@dataclass(frozen=True)
class Lookahead:
    p_gain: float = _num(0, 1e5)
    i_gain: float = _num(0, 1e5)
    integral_limit_N: float = _num(0, 1e6)
    lookahead_time_s: float = _num(0.05, 10)
    steps: float = _count(1, 10)
    step_decay: float = _num(0.01, 1)
    law: str = _choice("speed", "error", "pid", "2dof")
    c_pass: float = _num(0, 2)
    c_reg: float = _num(0, 2)
    c_1reg: float = _num(0, 2)
    undershoot_margin_m_s: float = _num(0, 5)


@dataclass(frozen=True)
class DriverCommon:
    alpha_zero_plus: float = _num(0, 0.05)
    beta_zero_plus: float = _num(0, 0.05)
    beta_standstill: float = _num(0, 1)
    pedal_lag_s: float = _num(0, 1)
    reaction_delay_s: float = _num(0, 1)
    knows_pedal_map: bool = field(metadata={"bool": True})


@dataclass(frozen=True)
class DriverLearn:
    """`[learn]` of driver.toml: the bench's driver learning the HCU's pedal map and regeneration
    (`driver/learning.py`), used when `enabled` (`--hcu-knowledge learn`)."""

    enabled: bool = field(metadata={"bool": True})
    alpha: list = _list(0, 1, min_len=3, increasing=True)
    speed_rpm: list = _list(300, 10000, increasing=True)
    regen_speed_rpm: list = _list(300, 10000, increasing=True)
    forgetting: float = _num(0.9, 1)
    share_prior_sd: float = _num(0.001, 1)
    share_noise_sd: float = _num(0.001, 1)
    regen_prior_sd_Nm: float = _num(0.1, 500)
    regen_noise_sd_Nm: float = _num(0.1, 500)
    steady_pedal_step: float = _num(0.0001, 0.2)


@dataclass(frozen=True)
class Driver:
    conventional_pi: ConventionalPi = None  # type: ignore[assignment]
    lookahead: Lookahead = None  # type: ignore[assignment]
    common: DriverCommon = None  # type: ignore[assignment]
    learn: DriverLearn = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Debounce:
    """Counter-based debouncing of one DTC monitor (ISO 14229-1 D.2, AUTOSAR Dem's counter-based
    debounce with jump to zero): counts up by one per HCU cycle with a failed test, down by one per
    cycle with a passed one; testFailed at +fail_cycles, testPassed at -pass_cycles."""

    fail_cycles: float = _count(1, 10000)
    pass_cycles: float = _count(1, 10000)


@dataclass(frozen=True)
class SocWindowMonitor(Debounce):
    low: float = _num(0, 1)
    high: float = _num(0, 1)


@dataclass(frozen=True)
class HcuDiagnostics:
    """`[diagnostics]` of hcu.toml: the HCU's UDS server and fault memory (read by `isg_hil.diag`)."""

    vin: str = _text(17)
    p2_ms: float = _count(1, 1000)
    p2_star_ms: float = _count(10, 60000)
    s3_ms: float = _count(100, 60000)
    confirm_cycles: float = _count(1, 255)
    aging_cycles: float = _count(1, 255)
    lost_communication: Debounce = None  # type: ignore[assignment]
    invalid_data: Debounce = None  # type: ignore[assignment]
    implausible_data: Debounce = None  # type: ignore[assignment]
    soc_window: SocWindowMonitor = None  # type: ignore[assignment]
    contactor: Debounce = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Calibration:
    """All calibration data of the car, one attribute per `ecus/*.toml` file."""

    vehicle: Vehicle
    tcu: Tcu
    mcu: Mcu
    bms: Bms
    ems: Ems
    hcu: Hcu
    driver: Driver


FILES = {"vehicle": Vehicle, "tcu": Tcu, "mcu": Mcu, "bms": Bms, "ems": Ems, "hcu": Hcu, "driver": Driver}
#: tables of a calibration file that a shell reads (`load_table`), not the model core
SHELL_TABLES = {"hcu": ("diagnostics",)}


def default_ecus_dir() -> Path:
    """`$ISG_HIL_ECUS`, else the repository's `ecus/`, else `./ecus`."""
    env = os.environ.get("ISG_HIL_ECUS")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[2] / "ecus"
    return repo if repo.is_dir() else Path("ecus")


def read_toml(path: Path, error: type[Exception], missing: str = "no such file") -> dict:
    """A TOML file as a dict; a missing, undecodable or malformed file is `error` in one line."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a UTF-8 text file") from None


def load_calibration(ecus_dir: Path | str | None = None) -> Calibration:
    """Load and check every calibration file of `ecus_dir`."""
    ecus_dir = Path(ecus_dir) if ecus_dir is not None else default_ecus_dir()
    parts = {}
    for name, cls in FILES.items():
        path = ecus_dir / f"{name}.toml"
        raw = read_toml(path, ConfigError, f"file not found (calibration of the {name.upper()} is missing)")
        raw = {k: v for k, v in raw.items() if k not in SHELL_TABLES.get(name, ())}
        parts[name] = _build(cls, raw, str(path), "")
    calibration = Calibration(**parts)
    _check_consistency(calibration, ecus_dir)
    return calibration


def load_table(ecus_dir: Path | str | None, name: str, table: str, cls: type) -> typing.Any:
    """Table `table` of `ecus_dir/name.toml` as the dataclass `cls`, checked like the rest."""
    path = (Path(ecus_dir) if ecus_dir is not None else default_ecus_dir()) / f"{name}.toml"
    raw = read_toml(path, ConfigError, f"file not found (calibration of the {name.upper()} is missing)")
    if table not in raw:
        raise ConfigError(f"{path}: table [{table}] missing")
    return _build(cls, raw[table], str(path), table + ".")


def _build(cls: type, raw: typing.Any, path: str, prefix: str) -> typing.Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: key '{prefix.rstrip('.')}': expected a table")
    hints = typing.get_type_hints(cls)
    values = {}
    known = {f.name for f in dataclasses.fields(cls)}
    for extra in sorted(set(raw) - known):
        raise ConfigError(f"{path}: key '{prefix}{extra}': unknown key (expected one of {', '.join(sorted(known))})")
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        if f.name not in raw:
            raise ConfigError(f"{path}: key '{key}': missing")
        value = raw[f.name]
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            values[f.name] = _build(kind, value, path, key + ".")
        else:
            values[f.name] = _check_value(value, kind, f.metadata, path, key)
    return cls(**values)


def _is_number(value: typing.Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_number(value: typing.Any, meta: typing.Mapping, path: str, key: str) -> float:
    if not _is_number(value):
        raise ConfigError(f"{path}: key '{key}': expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{path}: key '{key}': not a finite number")
    lo, hi = meta["lo"], meta["hi"]
    if not lo <= value <= hi:
        raise ConfigError(f"{path}: key '{key}': {value:g} is outside its physical range [{lo:g}, {hi:g}]")
    if meta.get("integer") and value != int(value):
        raise ConfigError(f"{path}: key '{key}': expected a whole number, got {value:g}")
    return value


def _check_value(value: typing.Any, kind: typing.Any, meta: typing.Mapping, path: str, key: str) -> typing.Any:
    if "text" in meta:
        if not isinstance(value, str) or len(value) != meta["text"] or not value.isascii() or not value.isprintable():
            raise ConfigError(f"{path}: key '{key}': expected {meta['text']} printable ASCII characters, got {value!r}")
        return value
    if meta.get("bool"):
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: key '{key}': expected true or false, got {value!r}")
        return value
    if "choices" in meta:
        if value not in meta["choices"]:
            raise ConfigError(f"{path}: key '{key}': {value!r} is not one of {', '.join(meta['choices'])}")
        return value
    if meta.get("matrix"):
        if not isinstance(value, list) or not value or not all(isinstance(row, list) for row in value):
            raise ConfigError(f"{path}: key '{key}': expected a list of rows (a table of numbers)")
        return [[_check_number(x, meta, path, f"{key}[{i}][{j}]") for j, x in enumerate(row)] for i, row in enumerate(value)]
    if kind is list:
        if not isinstance(value, list):
            raise ConfigError(f"{path}: key '{key}': expected a list of numbers, got {type(value).__name__}")
        if len(value) < meta["min_len"]:
            raise ConfigError(f"{path}: key '{key}': needs at least {meta['min_len']} values, has {len(value)}")
        numbers = [_check_number(x, meta, path, f"{key}[{i}]") for i, x in enumerate(value)]
        if meta.get("increasing") and any(b <= a for a, b in zip(numbers, numbers[1:])):
            raise ConfigError(f"{path}: key '{key}': values must be strictly increasing")
        return numbers
    return _check_number(value, meta, path, key)


def _check_consistency(cal: Calibration, ecus_dir: Path) -> None:
    """Cross-key rules that a single range cannot express."""

    def fail(file: str, key: str, problem: str) -> typing.NoReturn:
        if ecus_dir.suffix == ".toml":          # one file of overrides (e.g. an HCU description)
            raise ConfigError(f"{ecus_dir}: key '{file}.{key}': {problem}")
        raise ConfigError(f"{ecus_dir / (file + '.toml')}: key '{key}': {problem}")

    for name in ("engine_1300", "engine_1600"):
        eng: Engine = getattr(cal.ems, name)
        if len(eng.full_load_speed_rpm) != len(eng.full_load_torque_Nm):
            fail("ems", f"{name}.full_load_torque_Nm", "must have one value per full_load_speed_rpm")
        if len(eng.efficiency_speed_rpm) != len(eng.efficiency_indicated):
            fail("ems", f"{name}.efficiency_indicated", "must have one value per efficiency_speed_rpm")
    pedal = cal.hcu.pedal
    if len(pedal.map_phi) != len(pedal.map_speed_rpm):
        fail("hcu", "pedal.map_phi", "must have one row per map_speed_rpm")
    for i, row in enumerate(pedal.map_phi):
        if len(row) != len(pedal.map_alpha):
            fail("hcu", f"pedal.map_phi[{i}]", "must have one value per map_alpha")
        if any(b < a for a, b in zip(row, row[1:])):
            fail("hcu", f"pedal.map_phi[{i}]", "must not decrease with pedal travel")
    learn = cal.driver.learn
    if learn.alpha[0] != 0.0 or learn.alpha[-1] != 1.0:
        fail("driver", "learn.alpha", "must run from 0 to 1 (the whole pedal travel)")
    regen = cal.hcu.regen
    for key in ("phase1_Nm", "phase2_Nm"):
        if len(getattr(regen, key)) != len(regen.speed_rpm):
            fail("hcu", f"regen.{key}", "must have one value per regen.speed_rpm")
    soc = cal.hcu.soc
    if not soc.low < soc.high:
        fail("hcu", "soc.high", "must be above soc.low")
    if not soc.hard_low < soc.hard_high:
        fail("hcu", "soc.hard_high", "must be above soc.hard_low")
    bms = cal.bms
    if not bms.soc_hard_min < bms.soc_initial < bms.soc_hard_max:
        fail("bms", "soc_initial", "must lie strictly between soc_hard_min and soc_hard_max")
    if not bms.soc_hard_min <= soc.hard_low:
        fail("hcu", "soc.hard_low", "must not be below the BMS hard minimum (bms.toml soc_hard_min)")
    if soc.low + soc.dod_limit > bms.soc_hard_max:
        fail("hcu", "soc.dod_limit", "the DoD window top soc.low + dod_limit exceeds bms.toml soc_hard_max")


def with_overrides(calibration: Calibration, overrides: typing.Mapping[str, typing.Any],
                   where: str = "override") -> Calibration:
    """A copy of `calibration` with dotted keys replaced (`"vehicle.mass_kg": 1400`,
    `"hcu.soc.k_low": 40`), each value checked against its field's range as a file value is."""
    for key, value in overrides.items():
        parts = key.split(".")
        chain = [calibration]
        for name in parts[:-1]:
            node = chain[-1]
            if not dataclasses.is_dataclass(node) or name not in {f.name for f in dataclasses.fields(node)}:
                raise ConfigError(f"{where}: key '{key}': no calibration table '{name}'")
            chain.append(getattr(node, name))
        node, leaf = chain[-1], parts[-1]
        fields_by_name = {f.name: f for f in dataclasses.fields(node)} if dataclasses.is_dataclass(node) else {}
        if leaf not in fields_by_name or dataclasses.is_dataclass(getattr(node, leaf)):
            known = ", ".join(sorted(fields_by_name)) or "none"
            raise ConfigError(f"{where}: key '{key}': not a calibration value (known here: {known})")
        kind = typing.get_type_hints(type(node))[leaf]
        new = _check_value(value, kind, fields_by_name[leaf].metadata, where, key)
        for parent, name in zip(reversed(chain[:-1]), reversed(parts[:-1])):
            node = dataclasses.replace(node, **{leaf: new})
            new, leaf = node, name
            node = parent
        calibration = dataclasses.replace(node, **{leaf: new})
    _check_consistency(calibration, Path(where))
    return calibration
