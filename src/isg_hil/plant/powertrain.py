"""The powertrain integrator: equations 1, 2, 5, 6, 7 and 8 stepped at the plant step.

States: crank speed omega (engine + ISG, lumped inertia J_e), vehicle speed v, SoC.

    J_e  domega/dt = T_ice + T_isg - T_clt                                   (eq. 1)
    m_v  dv/dt     = r_v T_clt - (F_load + F_brk)                            (eq. 2)
    dSoC/dt        = -P_batt / C_batt                                        (eq. 7, 8)

The clutch is Karnopp's model (eq. 5, 6): outside the stick band |slip| > delta it transmits
T_c sgn(slip); inside, the stick torque T_stick, capped at f_s T_c. T_stick here carries one more
term than the paper's, J_e m_v slip/dt over the same denominator: it removes the residual slip
within one step, so a stuck clutch stays exactly stuck (a drifting slip would otherwise leave the
band and chatter) and momentum is conserved exactly (a test checks it).

The inputs (`Actuators`) are what the plant-side ECUs command; they are held constant over a
controller cycle while the plant takes several steps. The steps run in `integrate`, a plain
function of scalars because it runs a million times per drive cycle; the same equations in
readable form live in `vehicle.py`, `engine.py` and `battery.py`, and `tests/test_plant.py` holds
the two together. When numba is installed, `integrate` is compiled (`compiled_kernel()`); `ISG_HIL_FAST=0`
keeps the plain Python one, and the tests run both (`isg-hil bench` measures one against the other).

Work is accumulated with the mean speed of each step, so that the explicit-Euler energy balance
closes exactly: the kinetic energy a coasting car loses equals the road-load work.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

from isg_hil.plant.battery import Battery
from isg_hil.plant.engine import EngineModel
from isg_hil.plant.isg import IsgModel
from isg_hil.plant.vehicle import VehicleModel


@dataclass(slots=True)
class Actuators:
    """Plant inputs for one controller cycle (set by EMS, MCU, TCU and the brake pedal)."""

    combustion_torque: float = 0.0   # T_comb >= 0 (N m); brake torque is T_comb - T_f(omega)
    fuel_per_joule: float = 0.0      # kg per J of combustion work at the commanded point
    isg_torque: float = 0.0          # T_isg (N m), > 0 motoring
    isg_regen: bool = False          # the ISG torque is regenerative braking (for the energy split)
    clutch_torque: float = 0.0       # T_c, clutch capacity demanded by the TCU (N m, >= 0)
    gear: int = 0                    # engaged gear, 0 = neutral
    brake_force: float = 0.0         # F_brk = F_brk^max beta (N)


@dataclass(slots=True)
class PlantState:
    omega: float = 0.0       # crank speed (rad/s)
    v: float = 0.0           # vehicle speed (m/s)
    soc: float = 0.6
    clutch_torque: float = 0.0   # T_clt of the last step
    slip: float = 0.0            # omega - r_v v (eq. 6) of the last step
    stuck: bool = False          # the clutch was in its stick state in the last step
    energy: dict = field(default_factory=lambda: dict.fromkeys(ENERGY_KEYS, 0.0))
    fuel_kg: float = 0.0
    distance_m: float = 0.0


ENERGY_KEYS = ("air", "roll", "engine_loss", "mech_brake", "regen", "clutch_slip", "isg_motoring", "isg_generating")


class Plant:
    """Steps equations 1-8 with a fixed step `dt`."""

    def __init__(self, engine: EngineModel, isg: IsgModel | None, vehicle: VehicleModel, battery: Battery,
                 static_friction_factor: float, stick_band: float, dt: float, compiled: bool = True):
        self.engine, self.isg, self.vehicle, self.battery = engine, isg, vehicle, battery
        self.f_s = static_friction_factor
        self.delta = stick_band
        self.dt = dt
        self.kernel = compiled_kernel()[0] if compiled else integrate

    def advance(self, s: PlantState, a: Actuators, steps: int) -> None:
        """Integrate `steps` plant steps with the actuators held."""
        dt = self.dt
        veh, eng, bat = self.vehicle, self.engine, self.battery
        J_e, m_v = veh.engine_inertia, veh.mass_v
        c0, c1, c2 = eng.c0, eng.c1, eng.c2
        air_k, f_roll = veh.air_k, veh.roll_force
        r_v = veh.speed_ratio(a.gear)
        T_comb, T_isg, T_c = a.combustion_torque, a.isg_torque, a.clutch_torque
        F_brk = a.brake_force
        fuel_k = a.fuel_per_joule
        eta_chg, eta_dis, cap_J = bat.eta_charge, bat.eta_discharge, bat.capacity_J
        coupled = r_v > 0.0 and T_c > 0.0
        cap = self.f_s * T_c
        delta = self.delta
        denom = m_v + r_v * r_v * J_e
        w, v, soc = s.omega, s.v, s.soc
        if w == 0.0 and v == 0.0 and T_comb == 0.0 and T_isg <= 0.0 and T_isg >= 0.0:
            s.clutch_torque, s.slip, s.stuck = 0.0, 0.0, False
            return                        # engine and car at rest, no torque: every derivative is zero
        (w, v, soc, T_clt, slip, stuck, e_air, e_roll, e_fric, e_brk, e_clt, e_mot, e_gen, fuel,
         dist) = self.kernel(steps, dt, w, v, soc, J_e, m_v, c0, c1, c2, air_k, f_roll, r_v, T_comb, T_isg, T_c, F_brk,
                             fuel_k, eta_chg, eta_dis, cap_J, coupled, cap, delta, denom)
        s.omega, s.v, s.soc = w, v, soc
        s.clutch_torque, s.slip, s.stuck = T_clt, slip, stuck
        en = s.energy
        en["air"] += e_air
        en["roll"] += e_roll
        en["engine_loss"] += e_fric
        en["mech_brake"] += e_brk
        en["clutch_slip"] += e_clt
        en["isg_motoring"] += e_mot
        en["isg_generating"] += e_gen
        if a.isg_regen:
            en["regen"] += e_gen
        s.fuel_kg += fuel
        s.distance_m += dist


def integrate(steps, dt, w, v, soc, J_e, m_v, c0, c1, c2, air_k, f_roll, r_v, T_comb, T_isg, T_c, F_brk, fuel_k,
              eta_chg, eta_dis, cap_J, coupled, cap, delta, denom):
    """`steps` plant steps of eq. 1, 2, 5-8 with the inputs held (the straightforward Python loop;
    `compiled_kernel()` is this function compiled by numba when it is installed).
    Returns (omega, v, SoC, T_clt, slip, stuck, and the step's energies, fuel and distance)."""
    e_air = e_roll = e_fric = e_brk = e_clt = 0.0
    e_mot = e_gen = 0.0
    fuel = dist = 0.0
    T_clt = slip = 0.0
    stuck = False
    for _ in range(steps):
        T_f = c0 + (c1 + c2 * w) * w if w > 0.0 else 0.0
        T_e = T_comb - T_f + T_isg                       # engine + ISG torque on the crank
        F_air = air_k * v * v                            # eq. 3
        F_roll = f_roll if v > 0.0 else 0.0
        if coupled:
            slip = w - r_v * v                           # eq. 6
            if slip > delta:                             # eq. 5, slipping
                T_clt, stuck = T_c, False
            elif slip < -delta:
                T_clt, stuck = -T_c, False
            else:                                        # eq. 5, stick torque (see module doc)
                T_clt = (m_v * T_e + r_v * J_e * (F_air + F_roll + F_brk) + J_e * m_v * slip / dt) / denom
                stuck = -cap <= T_clt <= cap
                if not stuck:
                    T_clt = cap if T_clt > 0.0 else -cap
        else:                  # no torque through the clutch, but a gear in: the slip is still there
            T_clt, stuck = 0.0, False
            slip = w - r_v * v if r_v > 0.0 else 0.0
        # eq. 1
        w_new = w + (T_e - T_clt) * dt / J_e
        if w_new < 0.0:                                  # the crank does not turn backwards
            w_new = 0.0
        # eq. 2 (with the brakes and the rolling resistance holding a stopped car)
        F_drive = r_v * T_clt
        if v <= 0.0 and F_drive <= F_brk + f_roll:
            v_new = 0.0
        else:
            v_new = v + (F_drive - F_air - F_roll - F_brk) * dt / m_v
            if v_new < 0.0:
                v_new = 0.0
        v_mid = 0.5 * (v + v_new) * dt
        w_mid = 0.5 * (w + w_new) * dt
        e_air += F_air * v_mid
        e_roll += F_roll * v_mid
        e_brk += F_brk * v_mid
        e_fric += T_f * w_mid
        if not stuck and coupled:
            e_clt += abs(T_clt * slip) * dt
        # eq. 7 and 8
        p_mech = T_isg * w_mid
        if p_mech < 0.0:
            e_gen -= p_mech * eta_chg
            soc -= p_mech * eta_chg / cap_J
        else:
            e_mot += p_mech / eta_dis
            soc -= p_mech / eta_dis / cap_J
        fuel += T_comb * w_mid * fuel_k
        dist += v_mid
        w, v = w_new, v_new
    return w, v, soc, T_clt, slip, stuck, e_air, e_roll, e_fric, e_brk, e_clt, e_mot, e_gen, fuel, dist


@functools.cache
def compiled_kernel():
    """(`integrate` compiled by numba, its name), unless ISG_HIL_FAST=0 or numba is missing.

    Compiled (or loaded from numba's disk cache) on the first call, i.e. when the first `Plant` is
    built, before any loop runs; processes that build no plant (the HCU) never import numba."""
    if os.environ.get("ISG_HIL_FAST", "1") == "0":
        return integrate, "python"
    try:
        import numba
    except ImportError:
        return integrate, "python"
    f8, b1 = numba.types.float64, numba.types.boolean
    # an explicit signature compiles at import (or loads the on-disk cache), never inside a
    # real-time loop, and casts an int argument to float instead of compiling a second version
    signature = numba.types.Tuple((f8,) * 5 + (b1,) + (f8,) * 9)(numba.types.int64, *(f8,) * 20, b1, f8, f8, f8)
    # numpy's error model: no ZeroDivisionError check per division (every divisor is a calibrated,
    # positive quantity); it costs a third of the compiled time otherwise
    compiled = numba.njit(signature, cache=True, nogil=True, error_model="numpy")(integrate)
    return compiled, f"numba {numba.__version__}"

