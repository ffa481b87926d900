"""`isg-hil study lookahead`: the grid, the stated criterion, the outputs and the one-line errors."""

import subprocess
import sys

import pytest

from isg_hil.studies import lookahead as la


def _row(t_ad, steps, rms, switches, outside=0.0, cycle="c", regen="reg3"):
    return {"cycle": cycle, "regen": regen, "t_ad_s": t_ad, "steps": steps, "speed_rms_kmh": rms,
            "switches_per_min": switches, "outside_pct": outside}


def test_range_and_lists_parse_and_refuse_nonsense():
    assert la.parse_range("0.2:3.0:0.1") == [round(0.2 + 0.1 * i, 6) for i in range(29)]
    assert la.parse_range("0.5,1,2") == [0.5, 1.0, 2.0]
    for bad in ("3:1:0.1", "0.2:3:0", "a:b:c", "0,1"):
        with pytest.raises(la.StudyError):
            la.parse_range(bad)
    with pytest.raises(la.StudyError):
        la.parse_list("1,x", "--steps", int)


def test_criterion_takes_the_smallest_t_ad_within_5_percent_of_the_best_calm_tracking():
    rows = [_row(0.2, 1, 0.50, 7.0),              # best RMS but pumps the pedals: not admissible
            _row(0.5, 1, 0.70, 4.0), _row(0.8, 1, 0.68, 4.5), _row(1.0, 2, 0.66, 4.0),
            _row(1.5, 1, 0.60, 3.0, outside=3.0)]   # outside the band: not admissible
    chosen, verdict = la._choose(rows)
    assert verdict == "met" and (chosen["t_ad_s"], chosen["steps"]) == (0.8, 1)     # 0.68 <= 1.05 x 0.66


def test_criterion_falls_back_to_the_fewest_switches_and_says_so():
    rows = [_row(0.5, 1, 0.5, 9.0), _row(1.0, 3, 0.9, 7.1), _row(1.0, 1, 0.7, 7.2), _row(3.0, 1, 2.0, 6.0, outside=5)]
    chosen, verdict = la._choose(rows)
    assert verdict == "switches not reached" and (chosen["t_ad_s"], chosen["steps"]) == (1.0, 1)


def test_robust_choice_is_calm_on_the_most_cycles_then_tracks_best_in_the_worst_cycle():
    rows = [_row(0.5, 1, 1.0, 8.0, cycle="a"), _row(0.5, 1, 1.0, 8.0, cycle="b"),       # best RMS, never calm
            _row(1.0, 1, 1.1, 5.0, cycle="a"), _row(1.0, 1, 1.4, 6.0, cycle="b"),       # calm on a
            _row(1.5, 2, 1.2, 5.0, cycle="a"), _row(1.5, 2, 1.3, 7.0, cycle="b"),       # calm on a, better worst RMS
            _row(2.0, 1, 1.0, 4.0, cycle="a"), _row(2.0, 1, 3.0, 4.0, outside=9.0, cycle="b")]   # leaves the band on b
    robust = [b for b in la.best_choices(rows) if b["cycle"] == "*all*"]
    assert [(b["t_ad_s"], b["steps"]) for b in robust] == [(1.5, 2)]


@pytest.mark.slow
def test_study_runs_the_grid_and_writes_its_table_choices_and_figure(tmp_path):
    out = tmp_path / "study"
    done = subprocess.run([sys.executable, "-m", "isg_hil.cli", "study", "lookahead", "--cycle", "ece15",
                           "--t-ad", "0.5,1", "--steps", "1,2", "--regen", "reg3", "--workers", "1", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = (out / "lookahead.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 and lines[0].startswith("cycle,regen,t_ad_s,steps")
    assert "| ece15 | reg3 |" in (out / "best.md").read_text()
    assert (out / "lookahead.png").stat().st_size > 10_000
    assert "4 points (1 cycles x 2 t_ad x 2 N x 1 regeneration modes)" in done.stdout


@pytest.mark.parametrize("args, message", [(["--cycle", "wltc"], "unknown cycle 'wltc'"),
                                           (["--t-ad", "3:1:0.1"], "--t-ad"),
                                           (["--regen", "reg9"], "--regen"),
                                           (["--steps", "0"], "steps")])
def test_bad_study_options_end_in_one_line(tmp_path, args, message):
    done = subprocess.run([sys.executable, "-m", "isg_hil.cli", "study", "lookahead", *args, "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr


def test_target_switches_are_fewer_than_any_driver_needs_on_the_ece15():
    assert 0 < la.target_switches("ece15") < 25 * 60 / 195        # the ECE-15 has 4 hills in 195 s
