"""A process's resident memory, CPU time and thread count, and its children, read with psutil."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import psutil

BYTES_PER_MIB = 1024.0 * 1024.0
GONE = (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied)


@dataclass(frozen=True, slots=True)
class ProcessUsage:
    rss_mib: float  # VmRSS: resident memory, file-backed pages included
    rss_anon_mib: float  # RssAnon: the resident heap and stacks alone (what a leak grows)
    cpu_s: float  # user + system time since the process started
    threads: int

    def as_json(self) -> dict[str, float | int]:
        return dataclasses.asdict(self)


def usage_of(process: psutil.Process) -> ProcessUsage:
    """The process's usage now. On Linux psutil's `shared` is RssFile + RssShmem, so the resident
    memory less it is RssAnon."""
    with process.oneshot():
        memory, times, threads = process.memory_info(), process.cpu_times(), process.num_threads()
    return ProcessUsage(
        rss_mib=memory.rss / BYTES_PER_MIB,
        rss_anon_mib=(memory.rss - memory.shared) / BYTES_PER_MIB,
        cpu_s=times.user + times.system,
        threads=threads,
    )


def read_usage(pid: int) -> ProcessUsage | None:
    """The process's usage now, or None when it has gone (a zombie, exited but not reaped, too)."""
    try:
        process = psutil.Process(pid)
        return None if process.status() == psutil.STATUS_ZOMBIE else usage_of(process)
    except GONE:
        return None


def children(pid: int) -> list[int]:
    """The process's child processes (none when it has gone)."""
    try:
        return [child.pid for child in psutil.Process(pid).children()]
    except GONE:
        return []


def command_line(pid: int) -> str:
    """The process's arguments joined by spaces ('' when it has gone)."""
    try:
        return " ".join(psutil.Process(pid).cmdline())
    except GONE:
        return ""
