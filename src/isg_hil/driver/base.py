"""What every driver model shares: the states, the human operator's dead time and pedal lag."""

from __future__ import annotations

import math

from isg_hil.jit import compiled
from isg_hil.metrics import PEDAL_PRESSED

H1, H21, H22, H3 = 0, 1, 2, 3
STATES = ("H1", "H2,1", "H2,2", "H3")


@compiled
def derive_driver(p):
    """The pedal lag's gain per cycle (first order, discretised exactly), the perception buffer's
    length and the look-ahead steps n_ad = t_ad / cycle."""
    lag = p.driver_common_pedal_lag_s
    p.lag_gain = 1.0 - math.exp(-p.cycle_s / lag) if lag > 0.0 else 1.0
    p.delay_len = int(round(p.driver_common_reaction_delay_s / p.cycle_s)) + 1
    p.n_ad = max(1, int(round(p.driver_lookahead_lookahead_time_s / p.cycle_s)))


@compiled
def pedal_state_index(p, alpha, beta):
    """H-state label from the pedals, for drivers without explicit states."""
    if alpha > PEDAL_PRESSED:
        return H1
    if beta > PEDAL_PRESSED:
        return H3
    return H21 if alpha >= p.driver_common_alpha_zero_plus else H22


@compiled
def perceive(p, s, v):
    """The vehicle speed `reaction_delay_s` late (a pure dead time): a ring of delay_len speeds;
    the oldest (or, until it is full, the first) is what the driver sees."""
    s.delayed[s.delay_head] = v
    s.delay_head = s.delay_head + 1 if s.delay_head + 1 < p.delay_len else 0
    if s.delay_count < p.delay_len:
        s.delay_count += 1
        return s.delayed[0]
    return s.delayed[s.delay_head]


@compiled
def pedal_lag(p, s):
    """The driver's neuromuscular lag: first order on both pedals."""
    s.lag_alpha += p.lag_gain * (s.alpha - s.lag_alpha)
    s.lag_beta += p.lag_gain * (s.beta - s.lag_beta)
    s.alpha, s.beta = s.lag_alpha, s.lag_beta


@compiled
def standstill(p, s, v_d, v):
    """At rest with a target of zero: brake held, integrators reset. True if so."""
    if v_d <= 0.0 and v < 0.1:
        s.integral, s.base_state, s.correction = 0.0, H3, 0
        s.alpha, s.beta, s.driver_state = 0.0, p.driver_common_beta_standstill, H3
        return True
    return False
