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


def test_each_verb_is_one_module_of_the_cli_package():
    """`isg_hil.cli` only wires: every verb (and sub-verb) is handled by a function of the module named
    after the verb, so a newcomer finds `isg-hil trace diff` in cli/trace.py."""
    import argparse

    from isg_hil.cli import build_parser

    def handlers(parser, path, inherited=None):
        func = parser.get_default("func") or inherited
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not actions:
            yield path, func
            return
        for name, sub in actions[0].choices.items():
            yield from handlers(sub, path + [name], func)

    seen = list(handlers(build_parser(), []))
    assert len(seen) > 20
    for path, func in seen:
        assert func is not None, f"isg-hil {' '.join(path)} has no handler"
        assert func.__module__ == f"isg_hil.cli.{path[0]}", (path, func.__module__)


def test_the_result_table_shows_a_real_time_factor_below_one_as_it_is():
    """A bus run at 0.25x (the vcan VM) showed "0x": below 10 the factor keeps two digits."""
    from isg_hil.rundir import _factor

    assert [_factor(x) for x in (11849.8, 2.97, 0.25, 0.0)] == ["11,850x", "3x", "0.25x", "0x"]
