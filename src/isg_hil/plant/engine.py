"""The gasoline engine: full-load torque, friction (the paper's internal loss), fuel, E-line.

Section 2.3, assumption 2: the engine's internal loss is compensated by combustion torque under
idle speed control, and it is the torque that slows the vehicle when the fuel is cut. So the
brake torque is ``T_ice = T_comb - T_f(omega)`` with ``T_comb >= 0``; in fuel cut
``T_ice = T_ice^min = -T_f(omega)``.

Fuel follows a Willans line: the fuel power is the indicated (combustion) power over the indicated
efficiency, ``m_f = T_comb omega / (eta_i H_lhv)``, with eta_i a function of speed and a
full-load enrichment penalty. The E-line (figure 5b) is derived from it: at each speed, the brake
torque of the lowest BSFC.
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.maps import curve


@compiled
def friction(p, omega):
    """T_f(omega), the internal loss torque (N m, >= 0) at crank speed omega."""
    return p.engine_friction_c0_Nm + (p.engine_friction_c1_Nm_per_rad_s + p.engine_friction_c2_Nm_per_rad2_s2
                                      * omega) * omega if omega > 0.0 else 0.0


@compiled
def max_torque(p, omega):
    """T_ice^max(omega), the full-load brake torque."""
    return curve(p.engine_full_load_speed_rad_s_n, p.engine_full_load_speed_rad_s, p.engine_full_load_torque_Nm,
                 omega)


@compiled
def fuel_per_joule(p, omega, brake_torque, engine_max):
    """kg of fuel per J of combustion work: 1 / (eta_i H_lhv), eta_i lowered above the enrichment
    knee; `engine_max` is T_ice^max(omega)."""
    load = brake_torque / engine_max
    eta = curve(p.engine_efficiency_speed_rad_s_n, p.engine_efficiency_speed_rad_s, p.engine_efficiency_indicated,
                omega)
    knee = p.engine_enrichment_knee_load
    if load > knee:
        eta *= 1.0 - p.engine_enrichment_efficiency_loss * min(1.0, (load - knee) / (1.0 - knee))
    return 1.0 / (eta * p.ems_fuel_lhv_J_per_kg)


@compiled
def fuel_rate(p, omega, brake_torque):
    """Fuel mass flow m_f (kg/s) delivering `brake_torque` at `omega`; 0 in fuel cut."""
    combustion = brake_torque + friction(p, omega)
    if combustion <= 0.0 or omega <= 0.0:
        return 0.0
    return combustion * omega * fuel_per_joule(p, omega, brake_torque, max_torque(p, omega))


@compiled
def bsfc(p, omega, brake_torque):
    """Brake specific fuel consumption (g/kWh); inf at zero brake power."""
    power = brake_torque * omega
    return fuel_rate(p, omega, brake_torque) * 3.6e9 / power if power > 0 else float("inf")


@compiled
def linspace_point(start, stop, num, i):
    """The i-th of `num` evenly spaced values from start to stop (as numpy.linspace computes it)."""
    if i == num - 1:
        return stop
    return i * ((stop - start) / (num - 1)) + start


@compiled
def best_bsfc_torque(p, omega):
    """The brake torque of the lowest BSFC at omega, among `eline_search_loads` loads from 20 % to full load."""
    full = max_torque(p, omega)
    best, best_torque = float("inf"), 0.0
    n = int(p.ems_eline_search_loads)
    for i in range(n):
        torque = linspace_point(0.2, 1.0, n, i) * full
        value = bsfc(p, omega, torque)
        if value < best:
            best, best_torque = value, torque
    return best_torque


@compiled
def derive_eline(p):
    """The E-line of figure 5b at `p.eline_x.size` speeds over the full-load curve's range."""
    n = p.eline_x.shape[0]
    lo = p.engine_full_load_speed_rad_s[0]
    hi = p.engine_full_load_speed_rad_s[p.engine_full_load_speed_rad_s_n - 1]
    p.eline_n = n
    for i in range(n):
        omega = linspace_point(lo, hi, n, i)
        p.eline_x[i] = omega
        p.eline_y[i] = best_bsfc_torque(p, omega)


@compiled
def eline(p, omega):
    """T_el(omega): the E-line of figure 5b, the brake torque of the lowest BSFC."""
    return curve(p.eline_n, p.eline_x, p.eline_y, omega)
