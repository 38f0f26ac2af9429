"""Who commands the vehicle: one commander at a time, the Zenoh operator or one MAVLink client. Pure.

The first command a commander sends that the sim accepts makes it the commander. Another's commands
are refused, with who commands and how command changes hands, until the vehicle is disarmed (then
anyone may take it) or the commander has been silent for `silence_s` (PX4's data-link loss,
COM_DL_LOSS_T): a vehicle left holding in the air by a lost ground station can be taken over. The
link-loss failsafe meanwhile is the safety rules' (sim_host/safety.py), whichever link commands.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_host.refusal import Refusal

ZENOH_OPERATOR = "the Zenoh operator"


def mavlink_client(system_id: int, component_id: int) -> str:
    return f"MAVLink system {system_id} component {component_id}"


@dataclass(slots=True)
class Commander:
    silence_s: float  # SafetyConfig.commander_silence_s
    holder: str | None = None
    heard_s: float = float("-inf")  # when the holder was last heard from (sim time, s)

    def free(self, now_s: float, armed: bool) -> bool:
        return self.holder is None or not armed or now_s - self.heard_s > self.silence_s

    def refusal(self, who: str, now_s: float, armed: bool) -> Refusal | None:
        """Why a command from `who` is refused (another commands), or None. Changes nothing."""
        if who == self.holder or self.free(now_s, armed):
            return None
        silent_s = now_s - self.heard_s
        return Refusal(
            f"{self.holder} commands the vehicle (heard {silent_s:.1f} s ago); command passes when it "
            f"disarms or after {self.silence_s:g} s of silence"
        )

    def take(self, who: str, now_s: float) -> None:
        """A command from `who` was accepted: it commands now."""
        self.holder, self.heard_s = who, now_s

    def heard(self, who: str, now_s: float) -> None:
        """Anything from `who` (a command, refused or not; a MAVLink heartbeat) shows it is there."""
        if who == self.holder:
            self.heard_s = now_s
