"""Our plant behind its boundary (`plant.boundary`): set the inputs, step, read the outputs.

This is what the exported FMU runs (`fmu/slave.py` only adapts it to FMI): the parameters and the
initial state of a run (`sim.Records`, the calibration with the FMU's parameter values), and per
`doStep` the compiled `loop.plant_steps`, the very call the bus plant makes per event, one
`advance` per plant step. A step size that is not a whole number of plant steps is refused.
"""

from __future__ import annotations

import dataclasses
import typing

from isg_hil import config, loop
from isg_hil.options import RunOptions, VARIANTS
from isg_hil.plant.boundary import INPUTS, OUTPUTS
from isg_hil.sim import Records

#: the calibration values that are FMU parameters: every scalar the plant's equations use (the
#: derived ones, e.g. eq. 1's inertia J_e, follow from them); lists (gear ratios, maps) stay in
#: the FMU's copy of ecus/
PARAMETER_KEYS = (
    "vehicle.mass_kg", "vehicle.wheel_radius_m", "vehicle.frontal_area_m2", "vehicle.drag_coefficient",
    "vehicle.air_density_kg_m3", "vehicle.gravity_m_s2", "vehicle.rolling_coefficient", "vehicle.wheel_inertia_kgm2",
    "tcu.final_drive_ratio", "tcu.clutch.static_friction_factor", "tcu.clutch.stick_band_rad_s",
    "mcu.inertia_kgm2", "mcu.efficiency_charge", "mcu.efficiency_discharge",
    "bms.capacity_Ah", "bms.voltage_nominal_V", "bms.voltage_per_soc_V", "bms.resistance_ohm", "bms.soc_initial",
    "ENGINE.inertia_kgm2", "ENGINE.friction_c0_Nm", "ENGINE.friction_c1_Nm_per_rad_s",
    "ENGINE.friction_c2_Nm_per_rad2_s2",
)
#: SI units of the parameters, by the suffix of their key (FMI's unit syntax)
UNITS = (("_kg_m3", "kg/m3"), ("_kgm2", "kg.m2"), ("_m_s2", "m/s2"), ("_rad2_s2", "N.m.s2/rad2"),
         ("_Nm_per_rad_s", "N.m.s/rad"), ("_rad_s", "rad/s"), ("_m2", "m2"), ("_kg", "kg"), ("_m", "m"),
         ("_Nm", "N.m"), ("_Ah", "A.h"), ("_V", "V"), ("_ohm", "Ohm"))


@dataclasses.dataclass(frozen=True)
class Parameter:
    name: str           # the FMU variable: the calibration key
    start: float
    unit: str
    minimum: float
    maximum: float


def engine_table(variant: str) -> str:
    return f"ems.{VARIANTS[variant].engine}"


def parameters(cal: config.Calibration, variant: str) -> list[Parameter]:
    """The FMU parameters with their values in `cal`, units and the calibration schema's ranges."""
    out = []
    for key in PARAMETER_KEYS:
        key = key.replace("ENGINE", engine_table(variant))
        node, path = [cal], key.split(".")
        for name in path[:-1]:
            node.append(getattr(node[-1], name))
        leaf = path[-1]
        meta = {f.name: f for f in dataclasses.fields(node[-1])}[leaf].metadata
        unit = next((u for suffix, u in UNITS if leaf.endswith(suffix)), "1")
        out.append(Parameter(key, float(getattr(node[-1], leaf)), unit, float(meta["lo"]), float(meta["hi"])))
    return out


class PlantModel:
    def __init__(self, cal: config.Calibration, variant: str = "torquesplit", dt: float = 0.001):
        self.cal, self.variant = cal, variant
        self.opts = RunOptions(variant=variant, dt=dt)
        self.inputs = {p.name: p for p in INPUTS}
        self.outputs = {p.name: p for p in OUTPUTS}
        self.start()

    def start(self, overrides: typing.Mapping[str, float] | None = None) -> None:
        """The records of a run from the calibration with `overrides` (parameter name -> value)."""
        cal = config.with_overrides(self.cal, dict(overrides or {}), "FMU parameters") if overrides else self.cal
        self.records = Records.of(cal, self.opts)
        self.state = self.records.state
        self.steps_done = 0

    def set(self, name: str, value) -> None:
        self.state[self.inputs[name].field] = value

    def get(self, name: str):
        port = self.outputs.get(name) or self.inputs[name]
        value = self.state[port.field][0]
        return bool(value) if port.kind == "Boolean" else int(value) if port.kind == "Integer" else float(value)

    def step(self, seconds: float) -> None:
        steps = round(seconds / self.opts.dt)
        if steps < 1 or abs(steps * self.opts.dt - seconds) > 1e-9 * max(1.0, seconds):
            raise ValueError(f"step size {seconds:g} s is not a whole number of plant steps of {self.opts.dt:g} s")
        loop.plant_steps(self.records.params, self.state, steps)
        self.steps_done += steps
