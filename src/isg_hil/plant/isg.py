"""The ISG envelope: constant torque up to base speed, then constant power (both quadrants)."""

from __future__ import annotations

from isg_hil.jit import compiled


@compiled
def torque_limit(p, omega):
    """T_isg^max(omega) = min(T0, P_max / omega), the machine capability (figure 6, dashed)."""
    base, power = p.mcu_torque_base_Nm, p.mcu_power_max_W
    return base if omega * base <= power else power / omega
