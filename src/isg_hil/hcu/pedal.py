"""Pedal interpretation (section 2.4.1): T_drv_dem = Phi(alpha, omega) (T^_isg_max + T_ice_max).

Phi is the nonlinear map of figure 5a (`hcu.toml [pedal]`). At alpha = 0+ (pressed, but by
almost nothing) the demand is about zero: the engine only overcomes its own losses. At or below
the release threshold the pedal is released (alpha = 0-): fuel cut and REG3 phase 1.
"""

from __future__ import annotations

from isg_hil.jit import compiled
from isg_hil.maps import table, table_inverse


@compiled
def pedal_map(p, alpha, omega):
    """Phi(alpha, omega) of figure 5a: the share of the maximum torque the pedal asks for."""
    return table(p.hcu_pedal_map_alpha_n, p.hcu_pedal_map_alpha, p.hcu_pedal_map_speed_rad_s_n,
                 p.hcu_pedal_map_speed_rad_s, p.hcu_pedal_map_phi, alpha, omega)


@compiled
def pedal_travel(p, share, omega):
    """alpha with Phi(alpha, omega) = share: the pedal map inverted at the speed omega."""
    return table_inverse(p.hcu_pedal_map_alpha_n, p.hcu_pedal_map_alpha, p.hcu_pedal_map_speed_rad_s_n,
                         p.hcu_pedal_map_speed_rad_s, p.hcu_pedal_map_phi, share, omega)


@compiled
def released(p, alpha):
    """The gas pedal counts as released (alpha = 0-)."""
    return alpha <= p.hcu_pedal_released_below
