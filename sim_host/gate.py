"""The command gate: refuses commands that are stale, from the future, or out of order. Pure.

Stamps are the operator's wall clock (ns); `now_ns` is the sim's. Across machines the clocks must
agree to well within max_age_s (NTP or PTP), or every command is refused as stale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas import Header


@dataclass(slots=True)
class CommandGate:
    max_age_s: float = 0.5
    newest_stamp_ns: dict[str, int] = field(default_factory=dict)
    newest_seq: dict[str, int] = field(default_factory=dict)

    def check(self, key: str, header: Header, now_ns: int) -> str | None:
        """The reason to refuse this command, or None (and it becomes the newest for its key)."""
        age_s = (now_ns - header.stamp_ns) * 1e-9
        if age_s > self.max_age_s:
            return f"{key} seq {header.seq} is stale: {age_s:.3f} s old, limit {self.max_age_s} s"
        if age_s < -self.max_age_s:
            return (
                f"{key} seq {header.seq} is stamped {-age_s:.3f} s in the future: "
                "are the operator's and vehicle's clocks synchronised?"
            )
        newest = self.newest_stamp_ns.get(key)
        if newest is not None and header.stamp_ns <= newest:
            return (
                f"{key} seq {header.seq} is out of order: stamped before seq "
                f"{self.newest_seq[key]} which was already applied"
            )
        self.newest_stamp_ns[key] = header.stamp_ns
        self.newest_seq[key] = header.seq
        return None
