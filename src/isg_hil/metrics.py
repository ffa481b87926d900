"""The figures of a run (`summary.json`): speed tracking, pedal activity, energies, SoC, fuel."""

from __future__ import annotations

import numpy as np

TIME_TOLERANCE_S = 1.0          # every cycle's regulation: +-1 s (the speed tolerance is the cycle's)
PEDAL_PRESSED = 0.005           # a pedal counts as pressed above 0.5 % travel (the drivers use it too)


def tolerance_band(v_target_kmh: np.ndarray, sample_s: float, speed_kmh: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the regulation's band: min/max target over [t-1 s, t+1 s], widened by the
    cycle's speed tolerance (`DriveCycle.tolerance_kmh`: 2 km/h for R83 and GTR 15, 2 mph for the EPA)."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d      # here: the bus processes never call it

    width = 2 * int(round(TIME_TOLERANCE_S / sample_s)) + 1
    low = minimum_filter1d(v_target_kmh, width, mode="nearest") - speed_kmh
    high = maximum_filter1d(v_target_kmh, width, mode="nearest") + speed_kmh
    return low, high


def outside_tolerance_s(v_target_kmh: np.ndarray, v_kmh: np.ndarray, sample_s: float, speed_kmh: float) -> float:
    low, high = tolerance_band(v_target_kmh, sample_s, speed_kmh)
    return float(np.count_nonzero((v_kmh < low) | (v_kmh > high)) * sample_s)


def pedal_states(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """0 = gas (alpha > 0.5 %), 1 = neither, 2 = brake (beta > 0.5 %)."""
    states = np.ones(len(alpha), dtype=np.int8)
    states[alpha > PEDAL_PRESSED] = 0
    states[beta > PEDAL_PRESSED] = 2
    return states


def pedal_switches(alpha: np.ndarray, beta: np.ndarray) -> int:
    """Transitions between the three pedal states {gas, neither, brake}."""
    states = pedal_states(alpha, beta)
    return int(np.count_nonzero(np.diff(states)))


def kinetic_energy_given_up(v_m_s: np.ndarray, mass_kg: float, hysteresis_m_s: float = 0.1) -> float:
    """Sum of 1/2 m (v_start^2 - v_end^2) over every deceleration (J).

    A deceleration runs from a local maximum to the next local minimum; a turn counts only once the
    speed has moved back by `hysteresis_m_s`, so that tracking ripple is not counted as braking.
    """
    total = 0.0
    peak = trough = float(v_m_s[0])
    falling = False
    for x in v_m_s.tolist():
        if not falling:
            if x > peak:
                peak = x
            elif peak - x > hysteresis_m_s:
                falling, trough = True, x
        else:
            if x < trough:
                trough = x
            elif x - trough > hysteresis_m_s:
                total += 0.5 * mass_kg * (peak * peak - trough * trough)
                falling, peak = False, x
    if falling:
        total += 0.5 * mass_kg * (peak * peak - trough * trough)
    return total


def summarise(result, mass_kg: float, fuel_density_kg_per_L: float, cycle_name: str, repeat: int) -> dict:
    """`summary.json` of a run (docs/results.md has the definitions)."""
    r = result
    dt = r.cycle_s
    v_t, v = r.v_target * 3.6, r.v * 3.6
    error = v - v_t
    duration = r.cycle.duration_s
    distance_km = r.distance_m / 1000.0
    switches = pedal_switches(r.alpha, r.beta)
    last_start = (repeat - 1) * r.cycle.repeat_length
    fuel_g = r.fuel_kg * 1000.0
    last_fuel_g = float(r.fuel_g[-1] - r.fuel_g[last_start])
    last_km = float(r.distance_m_log[-1] - r.distance_m_log[last_start]) / 1000.0
    last_litres = last_fuel_g / 1000.0 / fuel_density_kg_per_L
    litres = r.fuel_kg / fuel_density_kg_per_L
    e = r.energy_J
    return {
        "cycle": cycle_name,
        "repeat": repeat,
        "driver": r.options.driver,
        "regen": r.options.regen,
        "regen_effective": r.regen_effective,
        "variant": r.options.variant,
        "dt_s": r.options.dt,
        "controller_cycle_s": r.cycle_s,
        "duration_s": round(duration, 6),
        "distance_km": distance_km,
        "speed_error_kmh": {
            "rms": float(np.sqrt(np.mean(error ** 2))),
            "max_abs": float(np.max(np.abs(error))),
            "outside_tolerance_s": outside_tolerance_s(v_t, v, dt, r.cycle.tolerance_kmh),
            "tolerance_kmh": r.cycle.tolerance_kmh,
        },
        "pedal": {"switches": switches, "switches_per_min": switches / (duration / 60.0)},
        "energy_kJ": {
            "air": e["air"] / 1e3,
            "roll": e["roll"] / 1e3,
            "engine_loss": e["engine_loss"] / 1e3,
            "kinetic": kinetic_energy_given_up(r.v, mass_kg) / 1e3,
            "mech_brake": e["mech_brake"] / 1e3,
            "regen": e["regen"] / 1e3,
            "clutch_slip": e["clutch_slip"] / 1e3,
            "isg_motoring_electric": e["isg_motoring"] / 1e3,
            "isg_generating_electric": e["isg_generating"] / 1e3,
        },
        "soc": {
            "start": float(r.soc[0]),
            "end": float(r.soc[-1]),
            "min": float(np.min(r.soc)),
            "max": float(np.max(r.soc)),
            "last_cycle_delta": float(r.soc[-1] - r.soc[last_start]),
        },
        "fuel": {
            "grams": fuel_g,
            "l_per_100km": litres / (distance_km / 100.0) if distance_km > 0 else 0.0,
            "last_cycle_grams": last_fuel_g,
            "last_cycle_l_per_100km": last_litres / (last_km / 100.0) if last_km > 0 else 0.0,
        },
        "engine_off_s": float(np.count_nonzero(~r.engine_on.astype(bool)) * dt),
        "engine_stalls": r.stalls,
        "wall_s": r.wall_s,
        "realtime_factor": duration / r.wall_s if r.wall_s > 0 else 0.0,
    }
