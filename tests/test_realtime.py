"""The real-time helpers: CPU affinity on request, refused in one phrase when it cannot be had."""

import os

import pytest

from isg_hil.realtime.loop import pin_to_cpus, try_realtime_priority

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no sched_setaffinity here")


@pytest.fixture
def restored_affinity():
    before = os.sched_getaffinity(0)
    yield before
    os.sched_setaffinity(0, before)


def test_pinning_to_one_cpu_takes_effect_and_is_reported(restored_affinity):
    cpu = min(restored_affinity)
    assert pin_to_cpus(str(cpu)) == f"CPU affinity {cpu}"
    assert os.sched_getaffinity(0) == {cpu}


@pytest.mark.parametrize("spec,words", [("x", "not CPU numbers: 'x'"), ("4095", "Invalid argument")])
def test_a_cpu_that_cannot_be_had_is_refused_in_the_summary_not_raised(restored_affinity, spec, words):
    assert pin_to_cpus(spec) == f"CPU affinity refused ({words})"
    assert os.sched_getaffinity(0) == restored_affinity


def test_the_environment_asks_for_it(restored_affinity, monkeypatch):
    monkeypatch.setenv("ISG_HIL_SCHED_FIFO", "0")
    monkeypatch.setenv("ISG_HIL_CPU_AFFINITY", str(min(restored_affinity)))
    assert f"CPU affinity {min(restored_affinity)}" in try_realtime_priority()
    monkeypatch.delenv("ISG_HIL_CPU_AFFINITY")
    assert not any(f.startswith("CPU affinity") for f in try_realtime_priority())
