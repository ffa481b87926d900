"""Record tests/data/stepping_reference.npz with the per-step plant shell (removed with it).

The per-step shell waits on `DeadlineClock` and reads `time`; here both are the world's clock.
"""

import sys
import types

import numpy as np

import stepping_rig as rig
from isg_hil.shell import plant as plant_module


class WorldDeadlineClock:
    """`DeadlineClock` on the world's clock: each step is due at t0 + n * period; waiting moves the
    world there (never back: a step after a pause is late, as on a real host)."""

    def __init__(self, world, period_s, spin_s=0.0, capacity=0):
        self.world, self.period, self.n, self.t0 = world, period_s, 0, 0.0
        self.misses = 0
        self.features = []
        self.lateness = None

    def start(self):
        self.t0, self.n = self.world.now, 0

    def wait_next(self):
        due = self.t0 + self.n * self.period
        self.world.advance(due)
        self.n += 1
        return max(0.0, self.world.now - due)

    def stats(self):
        return None


def main():
    world_box = {}

    def run_plant(world):
        world_box["w"] = world
        fake_time = types.SimpleNamespace(time=lambda: world.now, monotonic=lambda: world.now,
                                          perf_counter=lambda: world.now, sleep=lambda s: world.advance(world.now + s))
        plant_module.time = fake_time
        plant_module.DeadlineClock = lambda period, spin=0.0, capacity=0: WorldDeadlineClock(world, period)
        plant_module.try_realtime_priority = lambda: []
        plant = rig.build_plant(world)
        plant.bus_summary = types.MethodType(lambda self: {**_book(self)}, plant)
        return plant, plant.run()

    data = rig.record_reference(run_plant)
    rig.REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(rig.REFERENCE, **data)
    print(f"{rig.REFERENCE}: {len(data['in_t'])} HCU frames in, {len(data['sent_t'])} frames out, "
          f"{len(data['log'])} cycles")


def _book(plant):
    sup = plant.supervisors
    return {"messages": plant.book.summary(),
            "e2e": {x.codec.name: {"crc": x.crc_errors, "counter": x.counter_errors, "length": x.length_errors,
                                   "range": x.range_errors, "lost_frames": x.lost_frames, "timeouts": x.timeouts}
                    for x in sup},
            "timeouts": sum(x.timeouts for x in sup), "safe_state_s": round(plant.safe_state_s, 3),
            "safe_state_events": plant.safe_state_events, "unknown_frames": plant.book.unknown_frames}


if __name__ == "__main__":
    sys.exit(main())
