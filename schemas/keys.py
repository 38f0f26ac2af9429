"""Key expressions, with the optional namespace that lets several vehicles share one Zenoh network."""

from __future__ import annotations

import re
from dataclasses import dataclass

from schemas.messages import Message

_NAMESPACE_PATTERN = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")
HOSTS_PREFIX = "hosts"
# The roles of a host that is the vehicle on the bus: the simulator, or the bridge to a PX4 vehicle.
# The ground hosts wait for, and follow, either.
VEHICLE_ROLES = ("sim-host", "px4-bridge")
CLOCK_PREFIX = "clock"


@dataclass(frozen=True, slots=True)
class KeySpace:
    """Maps message types and host presence to full key expressions under a namespace."""

    namespace: str = ""

    def __post_init__(self) -> None:
        if self.namespace and not _NAMESPACE_PATTERN.match(self.namespace):
            raise ValueError(
                f"namespace '{self.namespace}' is not valid: use letters, digits, '_', '-' "
                "and '/' between parts (no wildcards, no leading or trailing '/')"
            )

    def full(self, relative_key: str) -> str:
        return f"{self.namespace}/{relative_key}" if self.namespace else relative_key

    def of(self, message_type: type[Message]) -> str:
        return self.full(message_type.KEY)

    def relative(self, full_key: str) -> str:
        prefix = f"{self.namespace}/" if self.namespace else ""
        if not full_key.startswith(prefix):
            raise ValueError(f"key '{full_key}' is not under namespace '{self.namespace}'")
        return full_key[len(prefix) :]

    def host_token(self, role: str, host_id: str) -> str:
        return self.full(f"{HOSTS_PREFIX}/{role}/{host_id}")

    def all_hosts(self) -> str:
        return self.full(f"{HOSTS_PREFIX}/**")

    def clock(self, role: str, host_id: str) -> str:
        """The key of a host's clock queryable (replies with the host's wall clock)."""
        return self.full(f"{CLOCK_PREFIX}/{role}/{host_id}")
