import os
from functools import lru_cache

import pytest

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions


def pytest_configure(config):
    """Under pytest-xdist each worker gets its own well-known embedded and socketcand ports (the ones a
    command meets on without --channel), so that two bus tests side by side never join each other's
    bus; ports the user set are kept."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw") and worker[2:].isdigit():
        from isg_hil.bus.embedded import DEFAULT_PORT, DEFAULT_SOCKETCAND_PORT

        n = 100 + int(worker[2:])
        os.environ.setdefault("ISG_HIL_EMBEDDED_PORT", str(DEFAULT_PORT + n))
        os.environ.setdefault("ISG_HIL_SOCKETCAND_PORT", str(DEFAULT_SOCKETCAND_PORT + n))


@pytest.fixture(autouse=True)
def own_fault_memory(tmp_path, monkeypatch):
    """Every HCU a test starts keeps its DTCs in a file of that test (not the user's state directory)."""
    monkeypatch.setenv("ISG_HIL_HCU_MEMORY", str(tmp_path / "hcu-fault-memory.json"))


@pytest.fixture(scope="session")
def cal():
    return config.load_calibration()


@lru_cache(maxsize=None)
def summary_of(t_to=None, driver="lookahead", regen="reg3", variant="torquesplit", dt=0.001, repeat=1, t_from=None,
               knowledge="ours"):
    """The summary of one offline run, once per option set for the whole test session; `knowledge`
    what the driver knows of our HCU (`--hcu-knowledge`: ours or learn)."""
    from isg_hil.run_inputs import hcu_knowledge

    cal = hcu_knowledge(config.load_calibration(), knowledge, offline=True)
    cycle = load_cycle("nedc", 0.01, repeat, t_from, t_to)
    result = sim.run(cycle, cal, RunOptions(driver=driver, regen=regen, variant=variant, dt=dt))
    return metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", repeat)
