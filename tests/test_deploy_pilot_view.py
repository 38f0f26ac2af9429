"""What the pilot's headset page draws, through each layout on loopback, with the layout's own configs.

A session with operator-host's config receives the sim's state streams, the answers to its model
and world queries, and presence, in every layout. In the secure layout (router, mutual TLS, fresh
certificates, the shipped policy) the 'operator' certificate can do that and no more: a vehicle
pose it puts, or a model its queryable offers, never reaches a host holding the 'avatar' one.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from conftest import wait_until
from intruder import FAKE_POSE

from deploy import certs
from deploy.layouts import LAYOUTS, config_files
from deploy.router import READY_MESSAGE
from harness.deployment import START_TIMEOUT_S
from harness.hosts import HostProcess, start_host
from schemas import (
    ArmJoints,
    Envelope,
    KeySpace,
    RobotModel,
    VehiclePose,
    VehicleStatus,
    WorldDescription,
    WorldObjects,
    decode,
)
from schemas.bus import Bus
from schemas.codec import M
from schemas.ports import free_tcp_port
from schemas.runtime import ZenohOptions, zenoh_config

PAGE_STREAMS = (VehiclePose, ArmJoints, WorldObjects, VehicleStatus)
SIM_ID = "sim-under-test"
IMPOSTOR_ID = "impostor"
ARRIVAL_TIMEOUT_S = 10.0  # deadlines: each condition is normally met within a fraction of a second


@dataclass
class VehicleSide:
    """A layout's vehicle machine on loopback (its router, if any, and sim-host) and every config."""

    layout: str
    configs: dict[str, Path]
    endpoint: str
    hosts: list[HostProcess]

    def session(self, role: str) -> zenoh.Session:
        """A session with `role`'s config of the layout ('operator', 'avatar'), dialling the vehicle."""
        options = ZenohOptions(
            connect=(self.endpoint,),
            config_file=self.configs[role],
            multicast_scouting=False,
            host_id=role,
            log_level="WARNING",
        )
        return zenoh.open(zenoh_config(options))

    def logs(self) -> str:
        return "\n".join(f"--- {host.name}\n{host.log_text()[-3000:]}" for host in self.hosts)

    def stop(self) -> None:
        for host in reversed(self.hosts):
            host.stop()


def start_vehicle_side(layout_name: str, out: Path) -> VehicleSide:
    """As harness/pingpong.py does: the layout's configs with fresh certificates, on a free port."""
    layout = LAYOUTS[layout_name]
    certs_dir = None
    if layout.scheme == "tls":
        certs_dir = out / "certs"
        certs.create_all(certs_dir, ["127.0.0.1"])
    configs = config_files(layout, out / "zenoh", certs_dir)
    endpoint = f"{layout.scheme}/127.0.0.1:{free_tcp_port()}"
    side = VehicleSide(layout_name, configs, endpoint, [])
    sim_flags = ["--zenoh-config", str(configs["vehicle"]), "--host-id", SIM_ID]
    if "router" in configs:
        router_flags = ["--zenoh-config", str(configs["router"]), "--listen", endpoint]
        side.hosts.append(start_host("zenoh-router", router_flags, out / "logs"))
        if not side.hosts[-1].wait_for_log(READY_MESSAGE, START_TIMEOUT_S):
            side.stop()
            raise RuntimeError(f"{layout_name}: the router did not start:\n{side.logs()}")
        sim_flags += ["--connect", endpoint]
    else:
        sim_flags += ["--listen", endpoint]
    side.hosts.append(start_host("sim-host", sim_flags, out / "logs"))
    return side


@pytest.fixture(scope="module")
def vehicle_side(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[str], VehicleSide]]:
    """The vehicle side of a layout, started on first use and kept for the next test of the same
    layout; one layout runs at a time (asking for another stops the previous one)."""
    current: list[VehicleSide] = []

    def side_of(layout: str) -> VehicleSide:
        if current and current[0].layout == layout:
            return current[0]
        while current:
            current.pop().stop()
        current.append(start_vehicle_side(layout, tmp_path_factory.mktemp(layout)))
        return current[0]

    try:
        yield side_of
    finally:
        while current:
            current.pop().stop()


def every_reply(session: zenoh.Session, message_type: type[M]) -> list[Envelope[M]]:
    """Every answer to a `get` on message_type's key, from every queryable (none consolidated away),
    each decoded and validated by schemas.decode; an error reply fails the test."""
    key = message_type.KEY
    replies = session.get(
        key, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE, timeout=5.0
    )
    envelopes = []
    for reply in replies:
        assert reply.ok is not None, f"{key}: error reply {reply.err}"
        envelopes.append(decode(message_type, reply.ok.payload.to_bytes(), key))
    return envelopes


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_operator_config_receives_everything_the_page_draws(
    layout: str, vehicle_side: Callable[[str], VehicleSide]
) -> None:
    side = vehicle_side(layout)
    with side.session("operator") as session:
        bus = Bus(session, KeySpace(), "operator-host", "pilot-view-test")
        presence = bus.presence()
        inboxes = [bus.inbox(message_type) for message_type in PAGE_STREAMS]
        assert presence.wait_for("sim-host", START_TIMEOUT_S), side.logs()
        assert SIM_ID in presence.online["sim-host"]
        sources: dict[str, Counter[str]] = {inbox.key: Counter() for inbox in inboxes}

        def every_stream_arrived() -> bool:
            for inbox in inboxes:
                sources[inbox.key].update(message.header.source for message in inbox.drain())
            return all(counts[SIM_ID] > 0 for counts in sources.values())

        assert wait_until(every_stream_arrived, ARRIVAL_TIMEOUT_S), (sources, side.logs())
        assert all(inbox.stats.rejected == 0 for inbox in inboxes)
        model, world = every_reply(session, RobotModel), every_reply(session, WorldDescription)
    assert [envelope.header.source for envelope in model + world] == [SIM_ID, SIM_ID], side.logs()
    assert model[0].body.name == "aerial_manipulator" and "<robot" in model[0].body.urdf_xml
    assert world[0].body.bodies and world[0].body.zones


def test_secure_operator_certificate_cannot_put_vehicle_state(
    vehicle_side: Callable[[str], VehicleSide],
) -> None:
    side = vehicle_side("secure")
    with side.session("operator") as operator, side.session("avatar") as avatar:
        watched = Bus(avatar, KeySpace(), "avatar-host", "watcher").inbox(VehiclePose)
        fake = Bus(operator, KeySpace(), "sim-host", IMPOSTOR_ID).publisher(VehiclePose)
        sources: Counter[str] = Counter()

        def sim_poses_kept_coming_while_faked() -> bool:
            fake.publish(FAKE_POSE)
            sources.update(message.header.source for message in watched.drain())
            return sources[SIM_ID] >= 100  # half a second of the sim's 200 Hz poses, fakes sent all along

        assert wait_until(sim_poses_kept_coming_while_faked, ARRIVAL_TIMEOUT_S), (sources, side.logs())
    assert sources[IMPOSTOR_ID] == 0, sources
    assert set(sources) == {SIM_ID}


def test_secure_operator_certificate_cannot_answer_queries_for_the_sim(
    vehicle_side: Callable[[str], VehicleSide],
) -> None:
    side = vehicle_side("secure")
    with side.session("operator") as operator, side.session("avatar") as avatar:
        impostor = Bus(operator, KeySpace(), "sim-host", IMPOSTOR_ID)
        impostor.serve(RobotModel, RobotModel(IMPOSTOR_ID, "<robot name='impostor'/>"))
        sources: Counter[str] = Counter()

        def the_sim_answered_again_and_again() -> bool:
            sources.update(envelope.header.source for envelope in every_reply(avatar, RobotModel))
            return sources[SIM_ID] >= 10  # ten queries to every queryable, over 0.1 s at least

        assert wait_until(the_sim_answered_again_and_again, ARRIVAL_TIMEOUT_S), (sources, side.logs())
        assert [e.header.source for e in every_reply(operator, RobotModel)].count(IMPOSTOR_ID) == 1
    assert sources[IMPOSTOR_ID] == 0, sources
    assert set(sources) == {SIM_ID}


@pytest.mark.parametrize("role", ["avatar", "operator", "monitor"])
def test_secure_readers_get_the_state_caches_through_the_router(
    role: str, vehicle_side: Callable[[str], VehicleSide]
) -> None:
    """The advanced pub/sub's traffic under <key>/@adv/pub/** passes the router's policy: a reader's
    certificate sees the sim's publisher tokens and gets the cached state from its queryables (what
    an advanced subscriber asks for when it joins or misses a sample), and its state inboxes take
    the newest status in (tests/test_deploy_files.py checks that other names are refused)."""
    side = vehicle_side("secure")
    with side.session(role) as session:
        bus = Bus(session, KeySpace(), "avatar-host", f"{role}-cache-reader")
        status = bus.inbox(VehicleStatus)
        assert bus.presence().wait_for("sim-host", START_TIMEOUT_S), side.logs()
        cached: list[Envelope[VehicleStatus]] = []

        def cache_answers() -> bool:
            # The cache replies on the samples' own key, as it does to an advanced subscriber.
            replies = session.get(
                f"{VehicleStatus.KEY}/@adv/pub/**", timeout=2.0, accept_replies=zenoh.ReplyKeyExpr.ANY
            )
            payloads = [reply.ok.payload.to_bytes() for reply in replies if reply.ok is not None]
            cached.extend(decode(VehicleStatus, payload, VehicleStatus.KEY) for payload in payloads)
            return bool(cached)

        assert wait_until(cache_answers, ARRIVAL_TIMEOUT_S), side.logs()
        assert {envelope.header.source for envelope in cached} == {SIM_ID}
        answers = session.liveliness().get(f"{VehiclePose.KEY}/@adv/pub/**", timeout=2.0)
        tokens = [str(answer.ok.key_expr) for answer in answers if answer.ok is not None]
        assert tokens and all(t.startswith(f"{VehiclePose.KEY}/@adv/pub/") for t in tokens), tokens
        assert wait_until(lambda: bool(status.drain()), ARRIVAL_TIMEOUT_S)
        assert status.stats.missed == 0 and status.stats.rejected == 0
