from functools import lru_cache

import pytest

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle

LOOP = {"compiled": True}      # which closed loop `summary_of` runs (the `both_loops` fixture sets it)


@pytest.fixture(scope="session")
def cal():
    return config.load_calibration()


@pytest.fixture(params=["compiled", "python"])
def both_loops(request):
    """Run the test on the compiled loop and on the Python loop (the paper's figures hold on both)."""
    LOOP["compiled"] = request.param == "compiled"
    yield request.param
    LOOP["compiled"] = True


def summary_of(t_to=None, driver="lookahead", regen="reg3", variant="torquesplit", dt=0.001, repeat=1, t_from=None):
    """The summary of one offline run, on the loop `both_loops` chose (the compiled one by default)."""
    return _summary_of(t_to, driver, regen, variant, dt, repeat, t_from, LOOP["compiled"])


@lru_cache(maxsize=None)
def _summary_of(t_to, driver, regen, variant, dt, repeat, t_from, compiled_loop):
    """Run the offline loop once per option set for the whole test session."""
    cal = config.load_calibration()
    cycle = load_cycle("nedc", 0.01, repeat, t_from, t_to)
    opts = sim.RunOptions(driver=driver, regen=regen, variant=variant, dt=dt, compiled_loop=compiled_loop)
    result = sim.run(cycle, cal, opts)
    return metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", repeat)
