"""The offline closed loop: driver, HCU, plant-side ECUs and plant in one process, no bus, no clock.

Each controller cycle (10 ms by default): the driver reads the cycle and the vehicle speed; the
ECUs report their status; the HCU answers with commands; the ECUs turn the commands into actuator
inputs; the plant integrates several plant steps (1 ms by default) with them held.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from isg_hil import config
from isg_hil.cycles import DriveCycle
from isg_hil.driver import ConventionalPiDriver, DriverKnowledge, RuleBasedDriver
from isg_hil.driver.base import DriverOutput, PedalLag, Perception
from isg_hil.hcu import VARIANTS, HcuStrategy
from isg_hil.hcu.pedal import PedalInterpreter
from isg_hil.hcu.regen import RegenStrategy
from isg_hil.hcu.variants import REGEN_MODES
from isg_hil.nodes import BmsNode, BrakeNode, EmsNode, McuNode, TcuNode
from isg_hil.plant import Actuators, Battery, EngineModel, IsgModel, Plant, PlantState, VehicleModel
from isg_hil.signals import HcuCommands, IsgMode, VehicleStatus

TIMESERIES_COLUMNS = (
    "t_s", "v_target_kmh", "v_kmh", "alpha", "beta", "driver_state", "gear", "engine_speed_rpm",
    "engine_torque_Nm", "isg_speed_rpm", "isg_torque_Nm", "clutch_torque_Nm", "clutch_slip_rad_s",
    "brake_force_N", "soc", "fuel_rate_g_s", "engine_state",
)


RPM_PER_RAD_S = 30.0 / 3.141592653589793


DRIVERS = ("pi", "lookahead")


class SimulationError(ValueError):
    """Options that cannot run (one-line message)."""


@dataclass
class RunOptions:
    driver: str = "lookahead"
    regen: str = "reg3"
    variant: str = "torquesplit"
    dt: float = 0.001
    cycle_s: float = 0.01
    log_every_s: float = 0.05
    soc_initial: float | None = None
    compiled_plant: bool = True       # the numba-compiled plant integrator if numba is installed (False: plain Python)
    compiled_loop: bool = True        # the whole closed loop compiled (isg_hil.kernel) where numba allows; False: Python


@dataclass
class Car:
    """Everything on the plant side plus the HCU, wired from one calibration."""

    plant: Plant
    state: PlantState
    ems: EmsNode
    mcu: McuNode
    tcu: TcuNode
    bms: BmsNode
    brakes: BrakeNode
    regen_mode: str                    # the regeneration in effect (the variant may have none)
    knowledge: DriverKnowledge
    battery: Battery
    vehicle: VehicleModel
    steps_per_cycle: int
    power_limits: tuple = (0.0, 0.0)   # the BMS's (charge, discharge) limits of this cycle
    isg_limits: tuple = (0.0, 0.0)     # the MCU's (motoring, generating) limits of this cycle


def check_options(opts: RunOptions) -> int:
    """The plant steps per controller cycle, or a one-line SimulationError for options that cannot run."""
    if opts.variant not in VARIANTS:
        raise SimulationError(f"unknown variant '{opts.variant}' (known: {', '.join(VARIANTS)})")
    if not 0 < opts.dt <= opts.cycle_s:
        raise SimulationError(f"--dt must be > 0 and at most the controller cycle {opts.cycle_s:g} s, got {opts.dt:g}")
    ratio = opts.cycle_s / opts.dt
    if abs(ratio - round(ratio)) > 1e-6:
        raise SimulationError(f"--dt {opts.dt:g} s must divide the controller cycle {opts.cycle_s:g} s")
    if opts.driver not in DRIVERS:
        raise SimulationError(f"unknown driver '{opts.driver}' (known: {', '.join(DRIVERS)})")
    if opts.regen not in REGEN_MODES:
        raise SimulationError(f"unknown regeneration '{opts.regen}' (known: {', '.join(REGEN_MODES)})")
    return int(round(ratio))


def build_car(cal: config.Calibration, opts: RunOptions) -> Car:
    steps_per_cycle = check_options(opts)
    variant = VARIANTS[opts.variant]
    engine = EngineModel(getattr(cal.ems, variant.engine), cal.ems)
    isg = IsgModel(cal.mcu) if variant.has_isg else None
    vehicle = VehicleModel(cal.vehicle, cal.tcu, engine.inertia, isg.inertia if isg else 0.0)
    battery = Battery(cal.bms, cal.mcu)
    plant = Plant(engine, isg, vehicle, battery, cal.tcu.clutch.static_friction_factor,
                  cal.tcu.clutch.stick_band_rad_s, opts.dt, compiled=opts.compiled_plant)
    soc0 = cal.bms.soc_initial if opts.soc_initial is None else opts.soc_initial
    state = PlantState(omega=cal.ems.idle_speed_rad_s, v=0.0, soc=soc0)
    regen_mode = variant.effective_regen(opts.regen)
    regen_model = RegenStrategy(regen_mode, cal.hcu, cal.vehicle.brake_force_max_N)
    knowledge = DriverKnowledge(vehicle, engine, isg if variant.torque_split else None, regen_model,
                                cal.ems.fuel_cut_min_speed_rad_s, cal.ems.idle_speed_rad_s,
                                PedalInterpreter(cal.hcu.pedal) if cal.driver.common.knows_pedal_map else None)
    return Car(plant, state, EmsNode(engine, cal.ems, opts.cycle_s), McuNode(isg, battery),
               TcuNode(cal.tcu, cal.ems.idle_speed_rad_s, opts.cycle_s), BmsNode(cal.bms, battery),
               BrakeNode(cal.vehicle.brake_force_max_N, blended=regen_mode in ("reg1", "reg2")), regen_mode,
               knowledge, battery, vehicle, steps_per_cycle)


def build_hcu(cal: config.Calibration, opts: RunOptions) -> HcuStrategy:
    """Our HCU strategy; it knows the engine only through its calibrated E-line."""
    if opts.variant not in VARIANTS:
        raise SimulationError(f"unknown variant '{opts.variant}' (known: {', '.join(VARIANTS)})")
    variant = VARIANTS[opts.variant]
    eline = EngineModel(getattr(cal.ems, variant.engine), cal.ems).eline
    return HcuStrategy(cal, variant, opts.regen, eline, opts.cycle_s)


def check_cycle_sampling(cycle: DriveCycle, opts: RunOptions) -> None:
    if abs(cycle.dt - opts.cycle_s) > 1e-12:
        raise SimulationError(f"the cycle is sampled every {cycle.dt:g} s, the controllers run every {opts.cycle_s:g} s")


def build_driver(name: str, cycle: DriveCycle, cal: config.Calibration, knowledge: DriverKnowledge, cycle_s: float):
    if name == "pi":
        return ConventionalPiDriver(cycle, cal.driver, cycle_s)
    if name == "lookahead":
        return RuleBasedDriver(cycle, cal.driver, knowledge, cycle_s)
    raise SimulationError(f"unknown driver '{name}' (known: {', '.join(DRIVERS)})")


def read_status(car: Car, drv: DriverOutput, status: VehicleStatus, brake_switch_above: float) -> None:
    """Fill the HCU's view from the sensors and the ECUs' last cycle (what the status frames carry)."""
    s, ems, mcu, tcu, bms = car.state, car.ems, car.mcu, car.tcu, car.bms
    omega = s.omega
    status.accel_pedal, status.brake_pedal = drv.alpha, drv.beta
    status.brake_switch = drv.beta > brake_switch_above
    status.vehicle_speed = s.v
    status.gear_select, status.clutch_open_request = drv.gear_select, drv.clutch_open
    status.engine_speed = omega
    status.engine_torque = ems.brake_torque
    status.engine_torque_max = ems.engine.max_torque(omega)
    status.engine_torque_min = ems.engine.min_torque(omega)
    status.engine_state = ems.state
    status.fuel_rate = ems.fuel_rate_kg_s * 1000.0
    charge, discharge = bms.power_limits(s.soc)
    motor, generator = mcu.limits(omega, charge, discharge, bms.contactor_closed)
    car.power_limits = (charge, discharge)
    car.isg_limits = (motor, generator)
    status.isg_speed, status.isg_torque = omega, mcu.torque
    status.isg_motor_limit, status.isg_generator_limit = motor, generator
    status.gear_actual, status.clutch_state = tcu.gear, tcu.state
    status.clutch_slip = s.slip
    status.soc = s.soc
    status.battery_voltage, status.battery_current = bms.voltage, bms.current
    status.charge_power_limit, status.discharge_power_limit = charge, discharge
    status.contactor_closed = bms.contactor_closed


def apply_commands(car: Car, cmd: HcuCommands, drv: DriverOutput, act: Actuators) -> None:
    """One cycle of the plant-side ECUs: the latest HCU commands become actuator inputs."""
    s = car.state
    act.combustion_torque, act.fuel_per_joule = car.ems.step(cmd, s.omega)
    motor, generator = car.isg_limits               # read this cycle by read_status
    act.isg_torque = car.mcu.step(cmd, motor, generator, car.bms.contactor_closed)
    act.isg_regen = cmd.isg_mode == IsgMode.REGEN
    car.bms.step(cmd.contactor_request, s.soc, act.isg_torque, s.omega)
    act.gear, act.clutch_torque = car.tcu.step(cmd, s.omega, s.slip, s.stuck)
    regen_torque = act.isg_torque if act.isg_regen else 0.0
    act.brake_force = car.brakes.force(drv.beta, regen_torque, car.vehicle.speed_ratio(act.gear))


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


class Recorder:
    """The per-cycle logs of a run and the 20 Hz timeseries; shared by the offline and bus loops."""

    def __init__(self, cycle: DriveCycle, opts: RunOptions):
        n = len(cycle.speed_m_s)
        self.cycle, self.opts = cycle, opts
        self.v, self.alpha, self.beta, self.soc, self.engine_on, self.fuel, self.dist = (np.empty(n) for _ in range(7))
        self.rows: list[tuple] = []
        self.log_every = max(1, int(round(opts.log_every_s / opts.cycle_s)))
        self.count = 0

    def record(self, k: int, car: Car, drv: DriverOutput, act: Actuators) -> None:
        s = car.state
        self.v[k], self.alpha[k], self.beta[k], self.soc[k] = s.v, drv.alpha, drv.beta, s.soc
        self.engine_on[k] = car.ems.running
        self.fuel[k], self.dist[k] = s.fuel_kg, s.distance_m
        self.count = k + 1
        if k % self.log_every == 0:
            rpm = s.omega * RPM_PER_RAD_S
            self.rows.append((k * self.opts.cycle_s, self.cycle.speed_m_s[k] * 3.6, s.v * 3.6, drv.alpha, drv.beta,
                              drv.state, act.gear, rpm, car.ems.brake_torque, rpm, act.isg_torque, s.clutch_torque,
                              s.slip, act.brake_force, s.soc, car.ems.fuel_rate_kg_s * 1000.0, int(car.ems.state)))

    def result(self, car: Car, wall_s: float) -> RunResult:
        """The run so far (a run stopped early is cut to the cycles it completed)."""
        n, s, opts = self.count, car.state, self.opts
        cycle = self.cycle if n == len(self.cycle.speed_m_s) else self.cycle.truncated(n)
        return RunResult(cycle, opts, opts.cycle_s, cycle.speed_m_s.copy(), self.v[:n].copy(), self.alpha[:n].copy(),
                         self.beta[:n].copy(), self.soc[:n].copy(), self.engine_on[:n].copy(), self.fuel[:n] * 1000.0,
                         self.dist[:n].copy(), self.rows, dict(s.energy), s.fuel_kg, s.distance_m, wall_s,
                         car.ems.stalls, car.regen_mode)


def run(cycle: DriveCycle, cal: config.Calibration, opts: RunOptions,
        progress: Callable[[float], None] | None = None) -> RunResult:
    """Drive `cycle` closed loop as fast as the CPU allows: on the compiled loop (`isg_hil.kernel`)
    when it can, else on the Python classes below (the definition and the benchmark baseline)."""
    check_cycle_sampling(cycle, opts)
    check_options(opts)
    if opts.compiled_loop and opts.compiled_plant:
        from isg_hil import kernel

        if kernel.usable(cal, opts):
            return kernel.run(cycle, cal, opts, progress)
    car = build_car(cal, opts)
    hcu = build_hcu(cal, opts)
    driver = build_driver(opts.driver, cycle, cal, car.knowledge, opts.cycle_s)
    brake_switch_above = cal.hcu.pedal.brake_switch_above
    n = len(cycle.speed_m_s)
    rec = Recorder(cycle, opts)
    progress_every = max(1, n // 200)
    status, act = VehicleStatus(), Actuators()
    s, plant, steps = car.state, car.plant, car.steps_per_cycle
    lag = PedalLag(cal.driver.common.pedal_lag_s, opts.cycle_s)
    perceive = Perception(cal.driver.common.reaction_delay_s, opts.cycle_s)
    started = time.perf_counter()
    for k in range(n):
        drv = lag(driver.step(k, perceive(s.v)))
        read_status(car, drv, status, brake_switch_above)
        cmd = hcu.step(status)
        apply_commands(car, cmd, drv, act)
        rec.record(k, car, drv, act)
        if k < n - 1:
            plant.advance(s, act, steps)
        if progress is not None and k % progress_every == 0:
            progress(k / (n - 1))
    wall = time.perf_counter() - started
    if progress is not None:
        progress(1.0)
    return rec.result(car, wall)
