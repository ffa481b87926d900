"""Batch sweeps: every variant runs with its own parameters, on any concurrent.futures executor."""

from concurrent.futures import ThreadPoolExecutor

import pytest

import isg_hil
from isg_hil.config import ConfigError
from isg_hil.batch import SweepError, variants_of

GRID = {"soc": [0.5, 0.6], "vehicle.mass_kg": [1300.0, 1564.0]}


def test_the_grid_is_every_combination_and_each_row_carries_its_own_parameters():
    assert variants_of(GRID) == [{"soc": 0.5, "vehicle.mass_kg": 1300.0}, {"soc": 0.5, "vehicle.mass_kg": 1564.0},
                                 {"soc": 0.6, "vehicle.mass_kg": 1300.0}, {"soc": 0.6, "vehicle.mass_kg": 1564.0}]
    rows = isg_hil.sweep(GRID, t_to=30.0)
    assert [(r["soc"], r["vehicle.mass_kg"]) for r in rows] == [(0.5, 1300.0), (0.5, 1564.0), (0.6, 1300.0), (0.6, 1564.0)]
    # the physics answers the parameters: more mass, more kinetic energy to regenerate; low SoC charges
    assert rows[1]["regen_kJ"] > rows[0]["regen_kJ"] and rows[3]["regen_kJ"] > rows[2]["regen_kJ"]
    assert rows[0]["soc_end"] > 0.5 and rows[0]["fuel_l_per_100km"] > rows[2]["fuel_l_per_100km"]


def test_an_executor_gives_the_same_rows():
    sequential = isg_hil.sweep(GRID, t_to=10.0)
    with ThreadPoolExecutor(2) as pool:
        threaded = isg_hil.sweep(GRID, t_to=10.0, executor=pool)
    drop = lambda rows: [{k: v for k, v in r.items() if k != "realtime_factor"} for r in rows]
    assert drop(threaded) == drop(sequential)


def test_a_local_dask_cluster_runs_the_sweep():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster, distributed.Client(cluster) as client:
        rows = isg_hil.sweep({"soc": [0.5, 0.6]}, t_to=20.0, executor=client.get_executor())
    assert [r["soc"] for r in rows] == [0.5, 0.6] and all(r["distance_km"] > 0 for r in rows)


@pytest.mark.parametrize("grid,words", [
    ({"vehicle.mass_kg": [-1.0]}, "outside its physical range"),
    ({"vehicle.mass": [1.0]}, "not a calibration value"),
    ({"soc": [0.95]}, "outside the battery's hard limits"),
    ({"soc": []}, "non-empty list"),
    ({"regen": ["reg9"]}, "unknown regeneration 'reg9'"),
    ({"driver": ["robot"]}, "unknown driver 'robot'"),
    ({"variant": ["base20"]}, "unknown variant 'base20'"),
])
def test_a_bad_variant_is_refused_before_anything_runs(grid, words):
    with pytest.raises((SweepError, ConfigError), match=words):
        isg_hil.sweep(grid, t_to=5.0)


def test_the_compiled_rows_are_the_python_loops_rows():
    """The compiled sweep computes its figures as it goes; `metrics` on the Python loop's log is the definition."""
    grid = [{"soc": 0.45, "driver": "pi"}, {"vehicle.mass_kg": 1450.0, "regen": "reg1"},
            {"driver.lookahead.lookahead_time_s": 2.0, "dt": 0.005}, {"variant": "base16"}]
    compiled = isg_hil.sweep(grid, t_from=0.0, t_to=200.0)
    python = isg_hil.sweep(grid, t_from=0.0, t_to=200.0, compiled=False)
    assert len(compiled) == len(python) == 4
    for a, b in zip(compiled, python):
        a, b = dict(a), dict(b)
        assert a.pop("realtime_factor") > 10 * b.pop("realtime_factor")
        assert a.keys() == b.keys()
        for key in a:
            assert a[key] == (pytest.approx(b[key], rel=1e-9, abs=1e-12) if isinstance(b[key], float) else b[key]), key
        assert b["pedal_switches"] > 0 and b["regen_kJ"] >= 0 and b["distance_km"] > 0.9


def test_a_plant_step_that_does_not_divide_the_cycle_is_refused():
    with pytest.raises(SweepError, match="variant 0: --dt 0.003 s must divide"):
        isg_hil.sweep({"dt": [0.003]}, t_to=5.0)
    with pytest.raises(SweepError, match="not a number"):
        isg_hil.sweep({"dt": ["fast"]}, t_to=5.0)
