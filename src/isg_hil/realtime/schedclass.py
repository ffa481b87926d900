"""The scheduling class of the HCU under test: `other` (as it starts), `fifo:N` or `rr:N`.

The bench's own processes (plant, relay) run SCHED_FIFO 10 where permitted (`loop.REALTIME_PRIORITY`)
and start their children as normal tasks, so an HCU given by `--hcu-cmd` competes with them only
for what the two real-time tasks leave over. `--hcu-priority fifo:10` puts it in their class: a
FIFO task runs as soon as it wakes, and FIFO tasks of one priority do not preempt one another.
The class is set in the child before it executes the command, so its threads and children have it.
"""

from __future__ import annotations

import os
import resource
from dataclasses import dataclass

POLICIES = {"fifo": "SCHED_FIFO", "rr": "SCHED_RR"}


class SchedulingClassError(ValueError):
    """A scheduling class that is malformed or not permitted here (one line)."""


@dataclass(frozen=True)
class SchedulingClass:
    policy: str = "other"          # other, fifo or rr
    priority: int = 0

    def __str__(self) -> str:
        return self.policy if self.policy == "other" else f"{self.policy}:{self.priority}"

    def check_permitted(self) -> None:
        """Raise SchedulingClassError here, in the parent, rather than fail inside a child."""
        if self.policy == "other":
            return
        if not hasattr(os, "sched_setscheduler"):
            raise SchedulingClassError(f"--hcu-priority {self}: real-time classes need Linux")
        policy = getattr(os, POLICIES[self.policy])
        low, high = os.sched_get_priority_min(policy), os.sched_get_priority_max(policy)
        if not low <= self.priority <= high:
            raise SchedulingClassError(f"--hcu-priority {self}: the priority must lie in [{low}, {high}]")
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
        if os.geteuid() != 0 and soft != resource.RLIM_INFINITY and soft < self.priority:
            raise SchedulingClassError(f"--hcu-priority {self}: not permitted (root, CAP_SYS_NICE or "
                                       f"an RLIMIT_RTPRIO of {self.priority} is needed; the limit is {soft})")

    def apply(self) -> None:
        """Give the calling process this class (for a `preexec_fn`)."""
        if self.policy != "other":
            os.sched_setscheduler(0, getattr(os, POLICIES[self.policy]), os.sched_param(self.priority))


def parse_scheduling_class(text: str) -> SchedulingClass:
    """`other`, `fifo:N` or `rr:N`."""
    name, _, number = text.strip().lower().partition(":")
    if name == "other" and not number:
        return SchedulingClass()
    if name in POLICIES and number.isdigit():
        return SchedulingClass(name, int(number))
    raise SchedulingClassError(f"--hcu-priority {text!r}: expected other, fifo:N or rr:N (N a priority, e.g. fifo:10)")
