"""A process's resident memory, CPU time and thread count, read from Linux's /proc (no dependency)."""

from __future__ import annotations

import contextlib
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

KIB_PER_MIB = 1024.0
PROC = Path("/proc")


@dataclass(frozen=True, slots=True)
class ProcessUsage:
    rss_mib: float  # VmRSS: resident memory, file-backed pages included
    rss_anon_mib: float  # RssAnon: the resident heap and stacks alone (what a leak grows)
    cpu_s: float  # user + system time since the process started
    threads: int

    def as_json(self) -> dict[str, float | int]:
        return dataclasses.asdict(self)


def status_fields(status_text: str) -> dict[str, str]:
    """/proc/PID/status as {field: value}, e.g. {"VmRSS": "123456 kB", "Threads": "12"}."""
    fields = {}
    for line in status_text.splitlines():
        name, _, value = line.partition(":")
        fields[name.strip()] = value.strip()
    return fields


def kib_field_mib(fields: dict[str, str], name: str) -> float:
    """A "NNN kB" field in MiB (0 when the kernel does not report it, e.g. for a zombie)."""
    value = fields.get(name, "0 kB").split()
    return int(value[0]) / KIB_PER_MIB if value else 0.0


def cpu_seconds(stat_text: str, ticks_per_s: int) -> float:
    """utime + stime from /proc/PID/stat. The command name (field 2) may hold spaces and
    parentheses, so the fields are counted from after its closing parenthesis."""
    after_name = stat_text[stat_text.rindex(")") + 2 :].split()
    utime_ticks, stime_ticks = int(after_name[11]), int(after_name[12])  # fields 14 and 15
    return (utime_ticks + stime_ticks) / ticks_per_s


def usage_of(status_text: str, stat_text: str, ticks_per_s: int) -> ProcessUsage:
    fields = status_fields(status_text)
    return ProcessUsage(
        rss_mib=kib_field_mib(fields, "VmRSS"),
        rss_anon_mib=kib_field_mib(fields, "RssAnon"),
        cpu_s=cpu_seconds(stat_text, ticks_per_s),
        threads=int(fields.get("Threads", "0")),
    )


def read_usage(pid: int) -> ProcessUsage | None:
    """The process's usage now, or None when it has gone."""
    try:
        status_text = (PROC / str(pid) / "status").read_text()
        stat_text = (PROC / str(pid) / "stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    if "VmRSS" not in status_text:  # a zombie: exited, not yet reaped
        return None
    return usage_of(status_text, stat_text, os.sysconf("SC_CLK_TCK"))


def children(pid: int) -> list[int]:
    """The process's child processes (none when it has gone)."""
    found: list[int] = []
    with contextlib.suppress(FileNotFoundError, ProcessLookupError):
        for task in (PROC / str(pid) / "task").iterdir():
            found.extend(int(child) for child in (task / "children").read_text().split())
    return found


def command_line(pid: int) -> str:
    """The process's arguments joined by spaces ('' when it has gone)."""
    try:
        return (PROC / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except (FileNotFoundError, ProcessLookupError):
        return ""
