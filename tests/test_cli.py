import json

from isg_hil.cli import main


def test_simulate_writes_summary_and_timeseries(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--to", "30", "--out", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("cycle", "repeat", "driver", "regen", "variant", "dt_s", "duration_s", "distance_km",
                "speed_error_kmh", "pedal", "energy_kJ", "soc", "fuel", "engine_off_s", "wall_s", "realtime_factor"):
        assert key in summary
    simulated_s = summary["duration_s"]       # simulated time of the segment, not a timing
    assert simulated_s == 30.0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("t_s", "v_target_kmh", "v_kmh", "alpha", "beta", "driver_state", "gear", "soc", "fuel_rate_g_s"):
        assert col in header
    assert main(["plot", str(out)]) == 0
    assert (out / "run.png").stat().st_size > 10000


def test_bad_option_is_one_line(capsys):
    assert main(["simulate", "--dt", "0.003", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--dt" in err
