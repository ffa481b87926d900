"""A plant FMU that is not ours: a simple longitudinal car written directly for PythonFMU.

Its own names, units and signs (rpm, km/h, %, kN; the electric machine's torque counted positive
when it generates), its own parameters, no isg-hil import: what a team would bring from its own
tool. A lumped crank (engine and machine), a clutch that sticks within a band and slips at its
capacity otherwise, a 5-speed gearbox, air drag and rolling resistance, a battery of fixed
voltage; it integrates with its own 1 ms sub-steps whatever the communication step.
"""

import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

RATIOS = (0.0, 3.455, 1.944, 1.286, 0.969, 0.800)


class SimpleCar(Fmi2Slave):
    author = "a team with its own plant"
    description = "simple longitudinal car: crank, sticking clutch, 5 gears, road load, battery"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # parameters
        self.car_mass = 1500.0            # kg
        self.cdA = 0.65                   # m2
        self.crr = 0.012
        self.wheel_r = 0.30               # m
        self.final_ratio = 4.06
        self.crank_J = 0.25               # kg m2
        self.friction_Nm = 8.0
        self.pack_Wh = 1200.0
        self.pack_V = 188.0
        self.soc0_pct = 60.0
        self.fail_after_s = 0.0           # > 0: doStep fails from then on (for the importer's error path)
        for name in ("car_mass", "cdA", "crr", "wheel_r", "final_ratio", "crank_J", "friction_Nm", "pack_Wh",
                     "pack_V", "soc0_pct", "fail_after_s"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        # inputs
        self.T_engine = 0.0               # N m
        self.T_gen = 0.0                  # N m, positive when the machine generates
        self.clutch_cap = 0.0             # N m
        self.gear_no = 0
        self.brake_kN = 0.0
        for name in ("T_engine", "T_gen", "clutch_cap", "brake_kN"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        self.register_variable(Integer("gear_no", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete))
        # outputs
        self.n_rpm = 800.0
        self.v_kmh = 0.0
        self.soc_pct = self.soc0_pct
        self.slip_rpm = 0.0
        self.locked = False
        self.odo_km = 0.0
        for name in ("n_rpm", "v_kmh", "soc_pct", "slip_rpm", "odo_km"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        self.register_variable(Boolean("locked", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete))

    def exit_initialization_mode(self):
        self.soc_pct = self.soc0_pct

    def do_step(self, current_time, step_size):
        if 0.0 < self.fail_after_s <= current_time:
            return False
        n = max(1, int(round(step_size / 0.001)))
        h = step_size / n
        w = self.n_rpm * math.pi / 30.0
        v = self.v_kmh / 3.6
        soc = self.soc_pct / 100.0
        k = RATIOS[self.gear_no] * self.final_ratio / self.wheel_r if 0 <= self.gear_no < len(RATIOS) else 0.0
        m, J = self.car_mass, self.crank_J
        for _ in range(n):
            T_crank = self.T_engine - (self.friction_Nm if w > 0.0 else 0.0) - self.T_gen
            F_road = 0.5 * 1.2 * self.cdA * v * v + (self.crr * m * 9.81 if v > 0.0 else 0.0)
            F_brake = self.brake_kN * 1000.0 if v > 0.0 else 0.0
            slip = w - k * v
            if k <= 0.0 or self.clutch_cap <= 0.0:
                T_c, stick = 0.0, False
            elif abs(slip) > 1.0:
                T_c, stick = math.copysign(self.clutch_cap, slip), False
            else:
                T_c = (m * T_crank + k * J * (F_road + F_brake) + J * m * slip / h) / (m + k * k * J)
                stick = abs(T_c) <= self.clutch_cap
                T_c = max(-self.clutch_cap, min(self.clutch_cap, T_c))
            w = max(0.0, w + (T_crank - T_c) / J * h)
            drive = k * T_c
            if v <= 0.0 and drive <= F_brake + self.crr * m * 9.81:
                v_new = 0.0
            else:
                v_new = max(0.0, v + (drive - F_road - F_brake) / m * h)
            self.odo_km += 0.5 * (v + v_new) * h / 1000.0
            v = v_new
            soc += self.T_gen * w * 0.9 * h / (self.pack_Wh * 3600.0)      # generating charges it
            self.locked = stick
            self.slip_rpm = (w - k * v) * 30.0 / math.pi
        self.n_rpm, self.v_kmh, self.soc_pct = w * 30.0 / math.pi, v * 3.6, soc * 100.0
        return True
