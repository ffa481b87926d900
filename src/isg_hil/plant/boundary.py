"""The plant's boundary: what the plant takes from the plant-side ECUs and gives back, in SI units.

Inside the state record the inputs are the actuators `s.act_*` that `loop.actuate` (EMS, MCU,
TCU, BMS, brakes) sets once per controller cycle and `powertrain.advance` holds over the cycle's
plant steps; the outputs are the states and integrals `advance` moves. An FMU that stands in for
the plant (`docs/fmu.md`) takes and gives exactly these. The ECUs stay ours: the engine's
combustion torque and fuel per joule come from the EMS (its maps), the battery's voltage and
current from the BMS (from the SoC and the ISG's power).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Port:
    name: str           # the FMU variable
    field: str          # the state record's field
    kind: str           # Real, Integer, Boolean
    unit: str           # SI, as FMI writes it ("" for none)
    description: str


INPUTS = (
    Port("engine_combustion_torque", "act_combustion_torque", "Real", "N.m",
         "indicated torque of the engine (the EMS's, before friction; 0 in fuel cut)"),
    Port("engine_fuel_per_joule", "act_fuel_per_joule", "Real", "kg/J",
         "fuel mass per joule of combustion work at the operating point (the EMS's efficiency map)"),
    Port("isg_torque", "act_isg_torque", "Real", "N.m", "ISG torque on the crank, + motoring, - generating (eq. 1)"),
    Port("isg_regenerating", "act_isg_regen", "Boolean", "", "the ISG's generating counts as regenerative braking"),
    Port("clutch_capacity", "act_clutch_torque", "Real", "N.m", "torque the clutch can transmit, T_c of eq. 5 (0: open)"),
    Port("gear", "act_gear", "Integer", "", "engaged gear, 0 neutral .. 5"),
    Port("brake_force", "act_brake_force", "Real", "N", "service brake force at the wheels, F_brk of eq. 2"),
)

OUTPUTS = (
    Port("crank_speed", "omega", "Real", "rad/s", "engine and ISG speed (one crank, eq. 1)"),
    Port("vehicle_speed", "v", "Real", "m/s", "vehicle speed (eq. 2)"),
    Port("soc", "soc", "Real", "1", "battery state of charge, 0..1 (eq. 7, 8)"),
    Port("clutch_torque", "clutch_torque", "Real", "N.m", "torque through the clutch (eq. 5)"),
    Port("clutch_slip", "slip", "Real", "rad/s", "crank speed minus gearbox input speed (eq. 6)"),
    Port("clutch_stuck", "stuck", "Boolean", "", "the clutch sticks (inside Karnopp's band, eq. 5)"),
    Port("fuel_mass", "fuel_kg", "Real", "kg", "fuel burnt since the start"),
    Port("distance", "distance_m", "Real", "m", "distance driven since the start"),
    Port("energy_air", "e_air", "Real", "J", "work of the air drag"),
    Port("energy_roll", "e_roll", "Real", "J", "work of the rolling resistance"),
    Port("energy_engine_friction", "e_engine_loss", "Real", "J", "engine friction work"),
    Port("energy_brake", "e_mech_brake", "Real", "J", "friction-brake work"),
    Port("energy_regen", "e_regen", "Real", "J", "electrical energy from regenerative braking"),
    Port("energy_clutch_slip", "e_clutch_slip", "Real", "J", "work dissipated in the slipping clutch"),
    Port("energy_isg_motoring", "e_isg_motoring", "Real", "J", "battery energy into the ISG"),
    Port("energy_isg_generating", "e_isg_generating", "Real", "J", "battery energy from the ISG"),
)
