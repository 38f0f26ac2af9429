"""The secure layout's Zenoh configs, generated: the router's access-control policy for a fleet, and
one client config per certificate.

A fleet is a list of vehicles, each named by its namespace (the hosts' `--namespace`; the empty
namespace is the single vehicle without one). Every certificate belongs to one role of one vehicle:
its common name is the role (`vehicle`, `operator`, `avatar`, `monitor`), followed by `@NAMESPACE`
when the vehicle has one (`operator@fleet/v1`). The policy grants each common name its role's rights
on its own vehicle's keys only, so the pilot of one vehicle cannot command another, one vehicle's
sim cannot speak for another, and a host may answer clock queries under its own role only.

`aerial-avatar-certs configs` writes these files; `deploy/zenoh/*-secure.json5` are this module's
output for the single vehicle with the defaults below (a test checks they match):

    aerial-avatar-certs configs --out deploy/zenoh --tls-dir /etc/aerial-avatar/tls
"""

from __future__ import annotations

import json
import re
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from schemas import ArmJoints, RobotModel, VehiclePose, VehicleStatus, WorldDescription, WorldObjects
from schemas.keys import CLOCK_PREFIX, HOSTS_PREFIX, KeySpace
from schemas.messages import STATE_TYPES

PORT = 7447
INSTALLED_TLS_DIR = Path("/etc/aerial-avatar/tls")  # where the shipped configs read the certificates
LISTEN_ADDRESS = "0.0.0.0"  # the router listens on every interface of the vehicle machine
GROUND_DIALS = "192.0.2.10"  # the example vehicle address the shipped ground configs dial
VEHICLE_DIALS = "localhost"  # sim-host reaches the router on its own machine
LEASE_MS = 1000  # a frozen host is noticed after this (Zenoh's default is 10 s)
ROUTER = "router"
# Each certificate role and the host role (presence, clock) it speaks for; the monitor announces nothing.
HOST_ROLE_OF = {"vehicle": "sim-host", "operator": "operator-host", "avatar": "avatar-host", "monitor": None}
ROLES = tuple(HOST_ROLE_OF)
# Host roles that run under another's certificate: avatar-host --serve-web's child, the web viewer's
# avatar (avatar_host.web_viewer.WEB_AVATAR_ROLE), announces itself and answers its clock as avatar-web.
COMPANION_ROLES = {"avatar-host": ("avatar-web",)}

_STATE = ("vehicle/**", "arm/**", "world/**")
_COMMANDS = ("cmd/**",)
_PAGE_STREAMS = tuple(t.KEY for t in (VehiclePose, VehicleStatus, ArmJoints, WorldObjects))
_PAGE_QUERIES = tuple(t.KEY for t in (RobotModel, WorldDescription))
# Zenoh's advanced pub/sub on the state keys (schemas/bus.py) speaks under <key>/@adv/pub/...: the
# publishers' heartbeats, cache queryables and liveliness tokens. `vehicle/**` does not include
# them (a wildcard never matches a chunk starting with '@'), so they have rules of their own.
_STATE_HISTORY = tuple(f"{t.KEY}/@adv/pub/**" for t in STATE_TYPES)
_STREAMS = tuple(t.KEY for t in STATE_TYPES)
_ALL_HOSTS = (f"{HOSTS_PREFIX}/**",)
_ALL_CLOCKS = (f"{CLOCK_PREFIX}/**",)
_PRESENCE = ("liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply")
_BARE_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INLINE_WIDTH = 100


def common_name(name: str, namespace: str) -> str:
    """The certificate common name of `name` (a role) on the vehicle of `namespace`."""
    return f"{name}@{namespace}" if namespace else name


def vehicle_dir(base: Path, namespace: str) -> Path:
    """Where a vehicle's certificates (or configs) are under base: base/NAMESPACE/, or base itself."""
    return base / namespace if namespace else base


@dataclass(frozen=True, slots=True)
class Fleet:
    """The vehicles sharing one router, by namespace; no namespace may contain another's keys."""

    namespaces: tuple[str, ...] = ("",)

    def __post_init__(self) -> None:
        if not self.namespaces:
            raise ValueError("a fleet needs at least one vehicle")
        for namespace in self.namespaces:
            KeySpace(namespace)  # raises on a malformed namespace
        if len(set(self.namespaces)) != len(self.namespaces):
            raise ValueError(f"a vehicle is listed twice in {list(self.namespaces)}")
        for outer in self.namespaces:
            for inner in self.namespaces:
                if outer != inner and (outer == "" or inner.startswith(f"{outer}/")):
                    raise ValueError(
                        f"vehicle namespaces '{outer}' and '{inner}' overlap: the keys of one would be "
                        "inside the other's (use sibling namespaces such as fleet/v1 and fleet/v2)"
                    )

    @classmethod
    def of(cls, namespaces: Sequence[str]) -> Fleet:
        return cls(tuple(namespaces) or ("",))


@dataclass(frozen=True, slots=True)
class Network:
    """Where the router listens and what the hosts dial (one TCP port, TLS only)."""

    port: int = PORT
    listen_address: str = LISTEN_ADDRESS
    ground_dials: str = GROUND_DIALS
    vehicle_dials: str = VEHICLE_DIALS

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ValueError(f"port {self.port} is not a TCP port (1 to 65535)")

    def listen(self) -> str:
        return f"tls/{self.listen_address}:{self.port}"

    def dials(self, role: str) -> str:
        address = self.vehicle_dials if role == "vehicle" else self.ground_dials
        return f"tls/{address}:{self.port}"


@dataclass(frozen=True, slots=True)
class Commented:
    """A value with a `//` comment written above it."""

    comment: str
    value: object


@dataclass(frozen=True, slots=True)
class Rule:
    name: str
    messages: tuple[str, ...]
    flow: str
    keys: tuple[str, ...]
    comment: str = ""


def _rules(host_role: str | None) -> list[Rule]:
    """Every rule a role of any vehicle may be given, keys relative to the vehicle's namespace."""
    rules = [
        Rule("command", ("put",), "ingress", _COMMANDS, "Only the pilot commands."),
        Rule("take-commands", ("declare_subscriber",), "ingress", _COMMANDS),
        Rule("deliver-commands", ("put",), "egress", _COMMANDS),
        Rule("publish-state", ("put", "declare_queryable", "reply"), "ingress", _STATE,
             "Only the vehicle puts state, declares a queryable or answers a query there."),
        Rule("read-state", ("declare_subscriber", "query"), "ingress", _STATE),
        Rule("publish-state-history", ("put", "declare_queryable", "reply", "liveliness_token"), "ingress",
             _STATE_HISTORY, "Only the vehicle's state publishers keep a cache: their heartbeats, cache "
             "queryables and replies, publisher tokens."),
        Rule("read-state-history", ("declare_subscriber", "query", "declare_liveliness_subscriber",
             "liveliness_query"), "ingress", _STATE_HISTORY,
             "A reader of the state streams asks the caches for the newest state and what it missed."),
        Rule("deliver-state-history", ("put", "reply", "query", "declare_queryable", "declare_subscriber",
             "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"), "egress",
             _STATE_HISTORY),
        Rule("deliver-cached-state", ("reply",), "egress", _STREAMS,
             "The caches reply on the stream's own key (an operator gets no other replies there)."),
        Rule("deliver-state", ("put", "reply"), "egress", _STATE),
        Rule("pilot-view-streams", ("declare_subscriber",), "ingress", _PAGE_STREAMS,
             "What the pilot's headset page draws, and nothing else under vehicle/, arm/, world/."),
        Rule("pilot-view-queries", ("query",), "ingress", _PAGE_QUERIES),
        Rule("deliver-pilot-view-streams", ("put",), "egress", _PAGE_STREAMS),
        Rule("deliver-pilot-view-replies", ("reply",), "egress", _PAGE_QUERIES),
        Rule("see-command-takers", ("declare_subscriber",), "egress", _COMMANDS,
             "The pilot sees who takes its commands (so its publishers see matching)."),
        Rule("query-vehicle", ("query",), "egress", _STATE),
        Rule("see-declarations", ("declare_subscriber", "declare_queryable"), "egress", (*_COMMANDS, *_STATE),
             "Who is subscribed to what, so publishers see matching."),
        Rule("watch-presence", ("declare_liveliness_subscriber", "liveliness_query"), "ingress", _ALL_HOSTS),
        Rule("deliver-presence", _PRESENCE, "egress", _ALL_HOSTS),
        Rule("read-everything", ("declare_subscriber", "query"), "ingress", (*_COMMANDS, *_STATE),
             "A read-only monitor watches every stream of its vehicle, the commands included."),
        Rule("ask-clocks", ("query",), "ingress", _ALL_CLOCKS,
             "Anyone may ask any host of its vehicle the time (teleop-bench's clock offsets)."),
        Rule("deliver-clock-replies", ("reply",), "egress", _ALL_CLOCKS),
        Rule("deliver-clock-queries", ("query", "declare_queryable"), "egress", _ALL_CLOCKS),
    ]  # fmt: skip
    if host_role is not None:
        own = (host_role, *COMPANION_ROLES.get(host_role, ()))
        also = f" (and {', '.join(own[1:])}, its companion)" if own[1:] else ""
        rules += [
            Rule(f"{host_role}-presence", ("liveliness_token",), "ingress",
                 tuple(f"{HOSTS_PREFIX}/{role}/*" for role in own),
                 f"A {host_role}{also} announces itself and no other role."),
            Rule(f"{host_role}-clock", ("declare_queryable", "reply"), "ingress",
                 tuple(f"{CLOCK_PREFIX}/{role}/*" for role in own),
                 f"It answers on its own clock/{host_role}/<id> only{also}."),
        ]  # fmt: skip
    return rules


_HOST = ("watch-presence", "deliver-presence", "ask-clocks", "deliver-clock-replies", "deliver-clock-queries")
POLICIES = {
    "vehicle": ("the vehicle publishes state, answers its queries, takes commands",
                ("publish-state", "publish-state-history", "deliver-state-history", "take-commands",
                 "deliver-commands", "query-vehicle", "see-declarations",
                 "sim-host-presence", "sim-host-clock", *_HOST)),
    "operator": ("only the pilot commands, and sees what its page draws",
                 ("command", "pilot-view-streams", "read-state-history", "deliver-state-history",
                  "deliver-cached-state",
                  "pilot-view-queries", "deliver-pilot-view-streams",
                  "deliver-pilot-view-replies", "see-command-takers", "operator-host-presence",
                  "operator-host-clock", *_HOST)),
    "avatar": ("the avatar only subscribes and queries",
               ("read-state", "read-state-history", "deliver-state-history", "deliver-state",
                "see-declarations", "avatar-host-presence",
                "avatar-host-clock", *_HOST)),
    "monitor": ("a monitor only watches and asks the time: it puts, announces and answers nothing",
                ("read-everything", "read-state-history", "deliver-state-history", "deliver-state",
                 "deliver-commands", "see-declarations", "watch-presence",
                 "deliver-presence", "ask-clocks", "deliver-clock-replies")),
}  # fmt: skip


def _rule_id(namespace: str, name: str) -> str:
    return f"{namespace}:{name}" if namespace else name


def _vehicle_acl(namespace: str) -> tuple[list[object], list[object], list[object]]:
    """The rules, subjects and policies of one vehicle's certificates."""
    keys = KeySpace(namespace)
    by_name: dict[str, Rule] = {}
    for host_role in HOST_ROLE_OF.values():
        by_name.update((rule.name, rule) for rule in _rules(host_role))
    used = dict.fromkeys(name for _, names in POLICIES.values() for name in names)
    rules: list[object] = []
    for name in used:
        rule = by_name[name]
        body = {
            "id": _rule_id(namespace, name),
            "messages": list(rule.messages),
            "flows": [rule.flow],
            "permission": "allow",
            "key_exprs": [keys.full(key) for key in rule.keys],
        }
        rules.append(Commented(rule.comment, body) if rule.comment else body)
    subjects: list[object] = [
        {"id": common_name(role, namespace), "cert_common_names": [common_name(role, namespace)]}
        for role in ROLES
    ]
    policies: list[object] = [
        Commented(
            f"{common_name(role, namespace)}: {what}",
            {"subjects": [common_name(role, namespace)], "rules": [_rule_id(namespace, n) for n in names]},
        )
        for role, (what, names) in POLICIES.items()
    ]
    return rules, subjects, policies


def access_control(fleet: Fleet) -> dict[str, object]:
    """The router's policy: every vehicle's certificates, each allowed its role on its vehicle only."""
    rules: list[object] = []
    subjects: list[object] = []
    policies: list[object] = []
    for namespace in fleet.namespaces:
        vehicle_rules, vehicle_subjects, vehicle_policies = _vehicle_acl(namespace)
        rules += vehicle_rules
        subjects += vehicle_subjects
        policies += vehicle_policies
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _link(tls: dict[str, object]) -> dict[str, object]:
    return {
        "protocols": ["tls"],
        "tls": {**tls, "enable_mtls": True, "close_link_on_expiration": True},
        "tx": {
            "lease": LEASE_MS,
            "queue": {"size": {"data": 16}, "congestion_control": {"drop": {"wait_before_drop": 20000}}},
        },
    }


def router_config(fleet: Fleet, tls_dir: Path, network: Network) -> dict[str, object]:
    return {
        "mode": "router",
        "listen": {"endpoints": [network.listen()]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": Commented(
                "Only TLS: nothing reaches this router unauthenticated. A client whose certificate "
                "expires is disconnected.",
                _link(
                    {
                        "root_ca_certificate": str(tls_dir / "ca.pem"),
                        "listen_certificate": str(tls_dir / f"{ROUTER}.pem"),
                        "listen_private_key": str(tls_dir / f"{ROUTER}-key.pem"),
                    }
                ),
            )
        },
        "access_control": Commented(
            "Who may do what, by certificate common name; anything no rule allows is dropped.",
            access_control(fleet),
        ),
    }


def client_config(role: str, namespace: str, tls_dir: Path, network: Network) -> dict[str, object]:
    certificates = vehicle_dir(tls_dir, namespace)
    return {
        "mode": "client",
        "connect": Commented(
            "A lost link is retried at once, then after 0.1, 0.2, 0.4 s and every 0.5 s (Zenoh's "
            "default backs off to every 4 s), so a restarted peer is found within about half a second.",
            {
                "endpoints": [network.dials(role)],
                "retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2},
            },
        ),
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": _link(
                {
                    "root_ca_certificate": str(tls_dir / "ca.pem"),
                    "connect_certificate": str(certificates / f"{role}.pem"),
                    "connect_private_key": str(certificates / f"{role}-key.pem"),
                }
            )
        },
    }


def _router_header(fleet: Fleet, network: Network) -> str:
    vehicles = ", ".join(repr(n) if n else "one vehicle without a namespace" for n in fleet.namespaces)
    return (
        f"Zenoh router of the secure layout, on {network.listen()}: zenoh-router --zenoh-config THIS\n"
        "Mutual TLS on every link: a client must show a certificate signed by the project's CA.\n"
        "Its common name then decides what it may do, on its own vehicle only.\n"
        f"Fleet: {vehicles}.\n"
        "Generated by aerial-avatar-certs configs (deploy/secure.py): regenerate, do not edit."
    )


def _client_header(role: str, namespace: str, network: Network) -> str:
    name = common_name(role, namespace)
    host = HOST_ROLE_OF[role] or "read-only tools (teleop-bench's probe, aerial-avatar-check)"
    flag = f" --namespace {namespace}" if namespace else ""
    return (
        f"Zenoh config of {host} in the secure layout: a client of the router at {network.dials(role)},\n"
        f"over mutual TLS with the '{name}' certificate. Use: --zenoh-config THIS{flag}\n"
        "(--connect tls/ADDRESS:PORT overrides the address: one the router's certificate names).\n"
        "Generated by aerial-avatar-certs configs (deploy/secure.py): regenerate, do not edit."
    )


def config_name(role: str) -> str:
    return f"{role}-secure.json5"


@dataclass(frozen=True, slots=True)
class SecureConfigs:
    router: Path
    hosts: dict[str, dict[str, Path]]  # namespace -> role -> file


def write_configs(out_dir: Path, fleet: Fleet, tls_dir: Path, network: Network) -> SecureConfigs:
    """The router's config in out_dir, each vehicle's host configs in out_dir/NAMESPACE/."""
    router = out_dir / config_name(ROUTER)
    _write(router, _router_header(fleet, network), router_config(fleet, tls_dir, network))
    hosts: dict[str, dict[str, Path]] = {}
    for namespace in fleet.namespaces:
        hosts[namespace] = {}
        for role in ROLES:
            path = vehicle_dir(out_dir, namespace) / config_name(role)
            config = client_config(role, namespace, tls_dir, network)
            _write(path, _client_header(role, namespace, network), config)
            hosts[namespace][role] = path
    return SecureConfigs(router, hosts)


def _write(path: Path, header: str, config: dict[str, object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    comment = "".join(f"// {line}\n" for line in header.splitlines())
    path.write_text(f"{comment}{render(config)}\n")


def render(value: object, indent: int = 0) -> str:
    """JSON5 text: bare keys, short objects and lists on one line, comments where Commented."""
    inline = _inline(value)
    if inline is not None and indent * 2 + len(inline) <= _INLINE_WIDTH:
        return inline
    pad, inner = "  " * indent, "  " * (indent + 1)
    if isinstance(value, dict):
        lines = [
            f"{_comment(item, inner)}{inner}{_key(key)}: {render(_plain(item), indent + 1)},"
            for key, item in value.items()
        ]
        return "{\n" + "\n".join(lines) + f"\n{pad}}}"
    if isinstance(value, list):
        lines = [f"{_comment(item, inner)}{inner}{render(_plain(item), indent + 1)}," for item in value]
        return "[\n" + "\n".join(lines) + f"\n{pad}]"
    return json.dumps(value)


def _inline(value: object) -> str | None:
    """One-line form, or None when value holds a comment."""
    if isinstance(value, Commented):
        return None
    if isinstance(value, dict):
        parts = [(key, _inline(item)) for key, item in value.items()]
        if any(text is None for _, text in parts):
            return None
        return "{ " + ", ".join(f"{_key(key)}: {text}" for key, text in parts) + " }"
    if isinstance(value, list):
        texts = [_inline(item) for item in value]
        if any(text is None for text in texts):
            return None
        return "[" + ", ".join(t for t in texts if t is not None) + "]"
    return json.dumps(value)


def _comment(value: object, pad: str) -> str:
    if not isinstance(value, Commented):
        return ""
    lines = textwrap.wrap(value.comment, width=_INLINE_WIDTH - len(pad) - 3)
    return "".join(f"{pad}// {line}\n" for line in lines)


def _plain(value: object) -> object:
    return value.value if isinstance(value, Commented) else value


def _key(key: object) -> str:
    text = str(key)
    return text if _BARE_KEY.match(text) else json.dumps(text)
