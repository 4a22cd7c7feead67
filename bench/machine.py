"""What every benchmark reports of the machine it ran on (the bench scripts import it from beside them)."""
from __future__ import annotations

import os
import platform

TICKS = os.sysconf("SC_CLK_TCK")


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo) with its family and model numbers, else what
    platform knows. A VM may name only the vendor ("AMD EPYC"): the numbers tell a Zen 2 (family 23)
    from a Zen 5 (family 26), ~2.5x apart per core here."""
    fields: dict[str, str] = {}
    try:
        for line in open("/proc/cpuinfo"):
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "cpu family", "model") and key not in fields:
                fields[key] = value.strip()
            if not line.strip() and fields:
                break                                  # the first CPU's block is enough
    except OSError:
        pass
    if "model name" in fields:
        numbers = (f" (family {fields['cpu family']}, model {fields['model']})"
                   if "cpu family" in fields and "model" in fields else "")
        return fields["model name"] + numbers
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / TICKS
