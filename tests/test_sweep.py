"""Sweeps: every point runs with its own parameters, on any concurrent.futures executor."""

from concurrent.futures import ThreadPoolExecutor

import pytest

import isg_hil
from isg_hil.config import ConfigError
from isg_hil.sweeps import SweepError, points_of

GRID = {"soc": [0.5, 0.6], "vehicle.mass_kg": [1300.0, 1564.0]}


def test_the_grid_is_every_combination_and_each_row_carries_its_own_parameters():
    assert points_of(GRID) == [{"soc": 0.5, "vehicle.mass_kg": 1300.0}, {"soc": 0.5, "vehicle.mass_kg": 1564.0},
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


def test_a_rows_figures_added_up_while_driving_are_the_metrics_of_the_logged_run(cal):
    """A sweep row is added up inside the loop (no log); `metrics` on the logged run is the definition."""
    from isg_hil import config, metrics, sim
    from isg_hil.cycles import load_cycle
    from isg_hil.options import RunOptions

    grid = [{"soc": 0.45, "driver": "pi"}, {"vehicle.mass_kg": 1450.0, "regen": "reg1"},
            {"driver.lookahead.lookahead_time_s": 2.0, "dt": 0.005}, {"variant": "base16"}]
    rows = isg_hil.sweep(grid, t_from=0.0, t_to=200.0)
    assert [r["point"] for r in rows] == [0, 1, 2, 3] and rows[3]["variant"] == "base16"
    for point, row in zip(grid, rows):
        run = {k: v for k, v in point.items() if k in ("soc", "driver", "regen", "variant", "dt")}
        opts = RunOptions(driver=run.get("driver", "lookahead"), regen=run.get("regen", "reg3"),
                          variant=run.get("variant", "torquesplit"), soc_initial=run.get("soc"),
                          dt=run.get("dt", 0.001))
        point_cal = config.with_overrides(cal, {k: v for k, v in point.items() if k not in run})
        result = sim.run(load_cycle("nedc", 0.01, 1, 0.0, 200.0), point_cal, opts)
        s = metrics.summarise(result, point_cal.vehicle.mass_kg, point_cal.ems.fuel_density_kg_per_L, "nedc", 1)
        expected = {"distance_km": s["distance_km"], "fuel_l_per_100km": s["fuel"]["l_per_100km"],
                    "soc_end": float(result.soc[-1]), "regen_kJ": s["energy_kJ"]["regen"],
                    "speed_rms_kmh": s["speed_error_kmh"]["rms"], "pedal_switches": s["pedal"]["switches"],
                    "outside_tolerance_s": s["speed_error_kmh"]["outside_tolerance_s"]}
        for key, value in expected.items():
            assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (point, key)
        assert row["pedal_switches"] > 0 and row["distance_km"] > 0.9


def test_a_plant_step_that_does_not_divide_the_cycle_is_refused():
    with pytest.raises(SweepError, match="point 0: --dt 0.003 s must divide"):
        isg_hil.sweep({"dt": [0.003]}, t_to=5.0)
    with pytest.raises(SweepError, match="not a number"):
        isg_hil.sweep({"dt": ["fast"]}, t_to=5.0)
