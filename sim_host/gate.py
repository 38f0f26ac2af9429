"""The command gate: refuses commands that are stale, from the future, or out of order. Pure.

Stamps are the operator's wall clock (ns); `now_ns` is the sim's. Across machines the clocks must
agree to well within max_age_s (NTP or PTP), or every command is refused as stale. Commands are
ordered by their stamps, per key, whoever sent them; their seqs are not used.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas import Header
from sim_host.refusal import Refusal

STAMP_FIELD = "header.stamp_ns"


@dataclass(slots=True)
class CommandGate:
    max_age_s: float  # the sim's is SimConfig.max_command_age_s
    newest_stamp_ns: dict[str, int] = field(default_factory=dict)
    newest_seq: dict[str, int] = field(default_factory=dict)

    def check(self, key: str, header: Header, now_ns: int) -> Refusal | None:
        """Why this command is refused, or None. Changes nothing: take() it once it is accepted."""
        age_s = (now_ns - header.stamp_ns) * 1e-9
        if age_s > self.max_age_s:
            return Refusal(
                f"seq {header.seq} is stale: {age_s:.3f} s old, limit {self.max_age_s} s", STAMP_FIELD
            )
        if age_s < -self.max_age_s:
            return Refusal(
                f"seq {header.seq} is stamped {-age_s:.3f} s in the future: "
                "are the operator's and vehicle's clocks synchronised?",
                STAMP_FIELD,
            )
        newest = self.newest_stamp_ns.get(key)
        if newest is not None and header.stamp_ns <= newest:
            return Refusal(
                f"seq {header.seq} is out of order: stamped no later than seq {self.newest_seq[key]}, "
                "already accepted on this key",
                STAMP_FIELD,
            )
        return None

    def take(self, key: str, header: Header) -> None:
        """An accepted command: the newest on its key, so no command stamped before it is taken."""
        self.newest_stamp_ns[key] = header.stamp_ns
        self.newest_seq[key] = header.seq
