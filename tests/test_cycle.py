import numpy as np
import pytest

from isg_hil.cycles import CycleError, load_cycle
from isg_hil.metrics import kinetic_energy_given_up


def test_nedc_duration_and_distance():
    c = load_cycle("nedc", 0.01)
    assert c.duration_s == pytest.approx(1180.0)
    assert c.distance_m / 1000 == pytest.approx(11.013, abs=0.002)   # nedc.md: the table integrates to 11.013 km


def test_reference_profile_energy_checks_of_nedc_md():
    c = load_cycle("nedc", 0.01)
    v = c.speed_m_s
    air = 0.5 * 1.20 * 0.31 * 2.03 * np.trapezoid(v ** 3, dx=c.dt)
    assert air / 1e3 == pytest.approx(1506, abs=3)
    assert kinetic_energy_given_up(v, 1564.0) / 1e3 == pytest.approx(1919, abs=2)


def test_gear_schedule_and_clutch_states():
    c = load_cycle("nedc", 0.01)
    at = lambda t: int(round(t / 0.01))
    assert c.gear[at(3)] == 0 and not c.clutch_open[at(3)]          # PM
    assert c.gear[at(8)] == 1 and c.clutch_open[at(8)]              # K1
    assert c.gear[at(13)] == 1 and not c.clutch_open[at(13)]        # accelerate in 1st
    assert c.gear[at(55)] == 2 and c.clutch_open[at(55)] and c.gear_change[at(55)]   # GC to 2nd
    assert c.clutch_open[at(26)] and not c.gear_change[at(26)]      # final deceleration declutched
    assert c.gear[at(780 + 80)] == 5 and c.gear[at(780 + 150)] == 4  # EUDC: 70 km/h in 5th, 50 in 4th


def test_repeat_and_segment():
    one = load_cycle("nedc", 0.01, 1, 0, 100)
    three = load_cycle("nedc", 0.01, 3, 0, 100)
    assert one.duration_s == pytest.approx(100)
    assert three.duration_s == pytest.approx(300)
    assert three.distance_m == pytest.approx(3 * one.distance_m, rel=1e-9)


@pytest.mark.parametrize("kwargs", [dict(name="wltc"), dict(repeat=0), dict(t_from=50, t_to=20), dict(t_to=2000)])
def test_bad_selection_is_a_clear_error(kwargs):
    with pytest.raises(CycleError):
        load_cycle(**{"name": "nedc", **kwargs})
