"""After a stall of the bench itself (the plant process, or the whole machine, stopped), the plant
catches up: the cycle starts it reaches a whole cycle or more late do not advance its command
supervision, since the HCU could not answer in them (`shell.plant.LATE_CYCLES_NOT_COUNTED`). In
the simulated world of `stepping_rig.py`: the machine freezes once, the HCU with it (what it would
have sent meanwhile comes after the freeze), and the plant must count the same command timeouts as
without the freeze; a bench that stays behind for longer counts them again."""

import heapq

import numpy as np
import pytest

import stepping_rig as rig
from isg_hil.shell import plant as plant_shell

FREEZE_AT_S = 10.0                      # between the reference's faults (8-9 s delay, 15 s disconnect)


class FreezingTimebase(rig.WorldTimebase):
    """The world's clock, with one freeze of `freeze_s` at the first wait past `at`: the plant wakes
    that much late, and every HCU frame due meanwhile arrives after the freeze, in its order."""

    def __init__(self, world, at: float, freeze_s: float):
        super().__init__(world)
        self.at, self.freeze_s, self.done = at, freeze_s, False

    def wait(self, deadline: float) -> bool:
        if self.done or deadline < self.at or self.freeze_s == 0.0:
            return super().wait(deadline)
        self.done = True
        end = deadline + self.freeze_s
        queue = []
        for arrival, seq, msg in self.world.to_plant:
            if self.world.now <= arrival < end:
                arrival = msg.timestamp = end + rig.LATENCY_S
            queue.append((arrival, seq, msg))
        heapq.heapify(queue)
        self.world.to_plant = queue
        self.world.advance(end)
        return False


def run_with_freeze(freeze_s: float):
    world = rig.replay_world(np.load(rig.REFERENCE))
    plant = rig.build_plant(world)
    plant.timebase = FreezingTimebase(world, FREEZE_AT_S, freeze_s)
    plant.run()
    return plant.bus_summary()


@pytest.fixture(scope="module")
def unfrozen():
    return run_with_freeze(0.0)


def test_a_freeze_of_the_machine_is_not_held_against_the_hcu(unfrozen):
    frozen = run_with_freeze(0.045)                      # four and a half cycles: past the 3-cycle timeout
    assert unfrozen["late_cycles"] == 0
    assert 4 <= frozen["late_cycles"] <= 5
    assert frozen["timeouts"] == unfrozen["timeouts"]
    assert len(frozen["safe_state_events"]) == len(unfrozen["safe_state_events"])


def test_without_the_catch_up_rule_the_same_freeze_times_the_hcu_out(unfrozen, monkeypatch):
    monkeypatch.setattr(plant_shell, "LATE_CYCLES_NOT_COUNTED", 0)
    frozen = run_with_freeze(0.045)
    assert frozen["late_cycles"] == 0 and frozen["timeouts"] > unfrozen["timeouts"]


def test_a_bench_that_stays_behind_counts_timeouts_again(unfrozen):
    """A freeze longer than LATE_CYCLES_NOT_COUNTED cycles: the cycle starts after those count."""
    frozen = run_with_freeze(0.01 * (plant_shell.LATE_CYCLES_NOT_COUNTED + 5))
    assert frozen["late_cycles"] == plant_shell.LATE_CYCLES_NOT_COUNTED
    assert frozen["timeouts"] > unfrozen["timeouts"]
