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
])
def test_a_bad_variant_is_refused_before_anything_runs(grid, words):
    with pytest.raises((SweepError, ConfigError), match=words):
        isg_hil.sweep(grid, t_to=5.0)
