"""How many of this process's cores other processes leave free, measured now.

``free_cores()`` samples the kernel's per-CPU idle counters (``/proc/stat``) of the CPUs this
process may run on (``os.sched_getaffinity``) over ``sample_s`` and rounds their summed idle
fraction: on 2 cores, one competing CPU-bound process leaves 1, a quiet machine 2. Where there
is no ``/proc/stat`` (not Linux) it answers the CPU count. The evaluations choose their MuJoCo
threads with it (``hopftrack.evaluate.protocol.physics_threads``): a thread more than the free
cores waits for a core at every control step.
"""

from __future__ import annotations

import os
import time


def usable_cpus() -> list[int]:
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return list(range(os.cpu_count() or 1))


def _idle_and_total(cpus: set[int]) -> tuple[int, int]:
    idle = total = 0
    with open("/proc/stat") as f:
        for line in f:
            head, *fields = line.split()
            if not head.startswith("cpu") or head == "cpu" or int(head[3:]) not in cpus:
                continue
            ticks = [int(x) for x in fields[:8]]  # user nice system idle iowait irq softirq steal
            idle += ticks[3] + ticks[4]
            total += sum(ticks)
    return idle, total


def free_cores(sample_s: float = 0.1) -> int:
    """The usable CPUs' summed idle fraction over ``sample_s`` seconds, rounded, in 1 .. their count."""
    cpus = usable_cpus()
    try:
        i0, t0 = _idle_and_total(set(cpus))
        time.sleep(sample_s)
        i1, t1 = _idle_and_total(set(cpus))
    except (OSError, ValueError, IndexError):
        return len(cpus)
    if t1 <= t0:
        return len(cpus)
    return max(1, min(len(cpus), round(len(cpus) * (i1 - i0) / (t1 - t0))))
