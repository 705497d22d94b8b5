"""What the machine is doing: the hypervisor's steal time (from /proc/stat), and reference workloads
measured beside a benchmark so that figures from different phases of this VM can be compared."""

from __future__ import annotations


def cpu_times(text: str | None = None) -> tuple[int, int]:
    """(steal, total) clock ticks of all CPUs from /proc/stat (or ``text`` in its format): steal is the
    time the hypervisor ran something else while this VM wanted the CPU; (0, 0) where there is none."""
    if text is None:
        try:
            with open("/proc/stat") as f:
                text = f.read()
        except OSError:
            return 0, 0
    for line in text.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu":
            ticks = [int(x) for x in fields[1:9]]  # user nice system idle iowait irq softirq steal
            ticks += [0] * (8 - len(ticks))
            return ticks[7], sum(ticks)
    return 0, 0


def steal_fraction(before: tuple[int, int], after: tuple[int, int]) -> float | None:
    """The share of CPU time stolen by the hypervisor between two :func:`cpu_times` readings (None if
    no time passed or the kernel does not count it)."""
    total = after[1] - before[1]
    return (after[0] - before[0]) / total if total > 0 else None
