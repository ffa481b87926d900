"""Requirement on the battery: the HCU keeps the SoC inside its window."""

import pytest

from isg_hil.testing.checks import first_time


@pytest.mark.requirement("REQ-SOC-1", "the SoC stays inside its window from a low and from a high start")
@pytest.mark.parametrize("scenario", ["soc_low", "soc_high"])
def test_soc_stays_inside_its_window(bench, requirements, scenario):
    run = bench.start(scenario)
    run.wait_done()
    w = requirements["soc"]
    t, soc = run.view.series("Soc", 0.0, run.duration_s)
    assert soc.size > 1000, f"only {soc.size} BMS_Status frames seen"
    low, high = w["min_pct"] - w["tolerance_pct"], w["max_pct"] + w["tolerance_pct"]
    run.expect(soc.min() >= low, f"REQ-SOC-1: SoC fell to {soc.min():.2f} % at {t[soc.argmin()]:.1f} s "
                                 f"(window {w['min_pct']:g}-{w['max_pct']:g} %)", seen_by=first_time(t, soc < low))
    run.expect(soc.max() <= high, f"REQ-SOC-1: SoC rose to {soc.max():.2f} % at {t[soc.argmax()]:.1f} s "
                                  f"(window {w['min_pct']:g}-{w['max_pct']:g} %)", seen_by=first_time(t, soc > high))
