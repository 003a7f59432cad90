"""The secure deployment, with real Zenoh sessions on loopback: mTLS admission and per-role ACL.

The router runs deploy/secure/router-secure.json5 and each client deploy/secure/<role>.json5,
loaded as production loads them; only the certificate paths (made by deploy/make-certs.sh in a
temporary folder) and the port are overridden with `Config.insert_json5`.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

pytestmark = pytest.mark.slow  # real processes over Zenoh, seconds each: CI's second step

REPO = Path(__file__).resolve().parents[2]
SECURE = REPO / "deploy" / "secure"
MAKE_CERTS = REPO / "deploy" / "make-certs.sh"
TLS = "transport/link/tls"

# role (= certificate common name) -> the deploy file its process loads
CLIENT_FILES = {
    "controller": "controller.json5",
    "robot": "robot.json5",
    "client-goal": "client.json5",
    "operator": "operator.json5",
}
# who may put each key; used to prove a path works before checking that a denied put is dropped
OWNER = {
    "goal": "client-goal",
    "state": "robot",
    "command": "controller",
    "status": "controller",
    "estop": "operator",
}
SILENCE_S = 1.0  # how long a denied put is given to (wrongly) arrive
DEADLINE_S = 10.0  # how long an allowed put may take to arrive, routes included


# --- certificates and helpers --------------------------------------------------------------


def make_certs(out: Path) -> Path:
    """Run deploy/make-certs.sh into `out`; fail loudly (not skip) without openssl."""
    if shutil.which("openssl") is None:
        pytest.fail("openssl is not installed: the security tests need it to make certificates")
    subprocess.run(["bash", str(MAKE_CERTS), str(out)], check=True, capture_output=True)
    return out


def issue_extra_cert(certs: Path, cn: str) -> None:
    """Sign a client certificate for `cn` with the test CA (a valid cert, an unlisted name)."""
    key, csr, crt, ext = (certs / f"{cn}{s}" for s in (".key", ".csr", ".crt", ".ext"))
    ext.write_text(f"extendedKeyUsage=clientAuth\nsubjectAltName=DNS:{cn}\n")
    ca, ca_key = certs / "ca.crt", certs / "ca.key"
    for args in (
        ["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", key],
        ["req", "-new", "-key", key, "-subj", f"/CN={cn}", "-out", csr],
        ["x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-set_serial", "4242"],
    ):
        if args[0] == "x509":
            args += ["-days", "2", "-extfile", ext, "-out", crt]
        subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True)


def close_session(session: zenoh.Session) -> None:
    """Close a session (the zenoh stub leaves Session.close untyped)."""
    session.close()  # type: ignore[no-untyped-call]  # untyped in the stub


def undeclare(entity: Any) -> None:
    """Undeclare a subscriber, queryable or token (untyped in the zenoh stub)."""
    entity.undeclare()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_until(condition: Callable[[], bool], timeout: float, *, poll: float = 0.02) -> bool:
    """Poll `condition` until it holds or `timeout` seconds pass; return whether it held."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(poll)
    return condition()


class Inbox:
    """Payloads received by one subscriber, safe to read from the test thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._payloads: list[bytes] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        """Subscriber callback: keep the payload."""
        with self._lock:
            self._payloads.append(sample.payload.to_bytes())

    @property
    def payloads(self) -> list[bytes]:
        """A copy of what arrived so far, in order."""
        with self._lock:
            return list(self._payloads)

    def has(self, payload: bytes) -> bool:
        """Whether `payload` arrived."""
        return payload in self.payloads


def put_until_received(session: zenoh.Session, key: str, inbox: Inbox, payload: bytes) -> None:
    """Put `payload` on `key` until `inbox` has it (subscriber routes take a moment to form)."""

    def delivered() -> bool:
        session.put(key, payload)
        return wait_until(lambda: inbox.has(payload), 0.1)

    if not wait_until(delivered, DEADLINE_S, poll=0.0):
        pytest.fail(f"allowed put on {key!r} never arrived within {DEADLINE_S} s")


# --- fixtures -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Certs:
    """Our test CA's certificates, and a second CA's (same file names) for impostors."""

    ours: Path
    rogue: Path


@pytest.fixture(scope="session")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Certs:
    ours = make_certs(tmp_path_factory.mktemp("certs"))
    issue_extra_cert(ours, "intruder")
    return Certs(ours=ours, rogue=make_certs(tmp_path_factory.mktemp("rogue-certs")))


def router_config(certs: Path, port: int) -> zenoh.Config:
    config = zenoh.Config.from_file(SECURE / "router-secure.json5")
    config.insert_json5("listen/endpoints", json.dumps([f"tls/localhost:{port}"]))
    for key, name in [
        ("root_ca_certificate", "ca.crt"),
        ("listen_private_key", "router.key"),
        ("listen_certificate", "router.crt"),
        ("connect_private_key", "router.key"),
        ("connect_certificate", "router.crt"),
    ]:
        config.insert_json5(f"{TLS}/{key}", json.dumps(str(certs / name)))
    return config


def client_config(
    port: int,
    *,
    file: str,
    ca: Path,
    cert: tuple[Path, str] | None,
    protocol: str = "tls",
) -> zenoh.Config:
    """deploy/secure/`file`, connecting to `port`, trusting `ca`, showing `cert` (dir, name)."""
    config = zenoh.Config.from_file(SECURE / file)
    config.insert_json5("connect/endpoints", json.dumps([f"{protocol}/localhost:{port}"]))
    if protocol != "tls":
        config.insert_json5("transport/link/protocols", json.dumps([protocol]))
    config.insert_json5(f"{TLS}/root_ca_certificate", json.dumps(str(ca)))
    if cert is None:
        config.insert_json5(f"{TLS}/enable_mtls", "false")
        config.insert_json5(f"{TLS}/connect_private_key", "null")
        config.insert_json5(f"{TLS}/connect_certificate", "null")
    else:
        folder, name = cert
        config.insert_json5(f"{TLS}/connect_private_key", json.dumps(str(folder / f"{name}.key")))
        config.insert_json5(f"{TLS}/connect_certificate", json.dumps(str(folder / f"{name}.crt")))
    return config


@dataclass
class Router:
    """A running secure router and the port it listens on."""

    session: zenoh.Session
    port: int


@pytest.fixture(scope="module")
def router(certs: Certs) -> Iterator[Router]:
    port = free_port()
    session = zenoh.open(router_config(certs.ours, port))
    try:
        yield Router(session, port)
    finally:
        close_session(session)


OpenAs = Callable[[str], zenoh.Session]


@pytest.fixture
def open_as(router: Router, certs: Certs) -> Iterator[OpenAs]:
    """Open a client session with a role's deploy file and certificate; all closed after."""
    with ExitStack() as stack:

        def open_session(role: str) -> zenoh.Session:
            file = CLIENT_FILES.get(role, "client.json5")
            config = client_config(
                router.port, file=file, ca=certs.ours / "ca.crt", cert=(certs.ours, role)
            )
            session = zenoh.open(config)
            stack.callback(close_session, session)
            return session

        yield open_session


def subscribe(session: zenoh.Session, key: str, stack: ExitStack) -> Inbox:
    inbox = Inbox()
    subscriber = session.declare_subscriber(key, inbox)
    stack.callback(undeclare, subscriber)
    return inbox


@pytest.fixture
def stack() -> Iterator[ExitStack]:
    with ExitStack() as s:
        yield s


# --- TLS admission --------------------------------------------------------------------------


def test_client_with_a_valid_certificate_connects(router: Router, open_as: OpenAs) -> None:
    """An mTLS client with a certificate from our CA opens a session that sees the router."""
    session = open_as("controller")
    assert wait_until(lambda: router.session.info.zid() in session.info.routers_zid(), 5.0)


def test_client_without_a_certificate_cannot_connect(router: Router, certs: Certs) -> None:
    """A client showing no certificate fails the TLS handshake: zenoh.open raises."""
    config = client_config(router.port, file="client.json5", ca=certs.ours / "ca.crt", cert=None)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        close_session(zenoh.open(config))


def test_client_with_a_certificate_from_another_ca_cannot_connect(
    router: Router, certs: Certs
) -> None:
    """A certificate with a listed name (CN=controller) signed by another CA is refused."""
    config = client_config(
        router.port,
        file="controller.json5",
        ca=certs.ours / "ca.crt",
        cert=(certs.rogue, "controller"),
    )
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        close_session(zenoh.open(config))


def test_client_refuses_a_router_it_does_not_trust(router: Router, certs: Certs) -> None:
    """A client whose CA did not sign the router's certificate will not talk to that router."""
    config = client_config(
        router.port,
        file="controller.json5",
        ca=certs.rogue / "ca.crt",
        cert=(certs.ours, "controller"),
    )
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        close_session(zenoh.open(config))


def test_plain_tcp_to_the_tls_port_cannot_connect(router: Router, certs: Certs) -> None:
    """A client speaking plain tcp to the router's TLS port gets no session."""
    config = client_config(
        router.port,
        file="client.json5",
        ca=certs.ours / "ca.crt",
        cert=None,
        protocol="tcp",
    )
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        close_session(zenoh.open(config))


# --- access control: allowed flows ----------------------------------------------------------


def test_goal_client_goal_reaches_the_controller(open_as: OpenAs, stack: ExitStack) -> None:
    """CN client-goal puts taskctl/r1/goal; a controller-identity subscriber receives it."""
    inbox = subscribe(open_as("controller"), "taskctl/r1/goal", stack)
    put_until_received(open_as("client-goal"), "taskctl/r1/goal", inbox, b'{"position":[0,0,1]}')


@pytest.mark.parametrize(
    ("publisher", "key", "subscriber"),
    [
        ("controller", "command", "robot"),
        ("robot", "state", "controller"),
        ("controller", "status", "client-goal"),
        ("controller", "status", "operator"),
        ("operator", "estop", "robot"),
        ("operator", "estop", "controller"),
        ("operator", "resume", "robot"),
        ("robot", "health", "controller"),
        ("robot", "health", "operator"),
    ],
)
def test_allowed_flow_is_delivered(
    open_as: OpenAs, stack: ExitStack, publisher: str, key: str, subscriber: str
) -> None:
    """Each flow of the protocol's roles works end to end through the secure router."""
    inbox = subscribe(open_as(subscriber), f"taskctl/r1/{key}", stack)
    put_until_received(open_as(publisher), f"taskctl/r1/{key}", inbox, f"{publisher}".encode())


def test_liveliness_and_info_work_for_their_roles(open_as: OpenAs) -> None:
    """The robot sees the controller's token; a goal client gets the controller's info reply."""
    controller, robot, client = open_as("controller"), open_as("robot"), open_as("client-goal")
    token = controller.liveliness().declare_token("taskctl/r1/alive/controller")
    queryable = controller.declare_queryable(
        "taskctl/r1/info", lambda query: query.reply(query.key_expr, b'{"urdf":"..."}')
    )
    try:

        def sees_controller() -> bool:
            replies = robot.liveliness().get("taskctl/r1/alive/*", timeout=1.0)
            return [str(r.ok.key_expr) for r in replies if r.ok] == ["taskctl/r1/alive/controller"]

        def info() -> list[bytes]:
            replies = client.get("taskctl/r1/info", timeout=1.0)
            return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]

        assert wait_until(sees_controller, 5.0)
        assert wait_until(lambda: info() == [b'{"urdf":"..."}'], 5.0)
    finally:
        undeclare(queryable)
        undeclare(token)


def test_the_robot_sees_the_controller_s_lease_and_a_client_cannot_take_one(
    open_as: OpenAs,
) -> None:
    """The lease token reaches the robot and controllers; a goal client's is never seen.

    Only controllers may hold a lease.
    """
    controller, robot, client = open_as("controller"), open_as("robot"), open_as("client-goal")
    token = controller.liveliness().declare_token("taskctl/r1/lease/serve-a")
    fake = client.liveliness().declare_token("taskctl/r1/lease/intruder")
    try:

        def leases(session: Any) -> list[str]:
            replies = session.liveliness().get("taskctl/r1/lease/*", timeout=1.0)
            return sorted(str(r.ok.key_expr) for r in replies if r.ok)

        assert wait_until(lambda: leases(robot) == ["taskctl/r1/lease/serve-a"], 5.0), leases(
            robot
        )
        assert leases(open_as("controller")) == ["taskctl/r1/lease/serve-a"]
    finally:
        undeclare(fake)
        undeclare(token)


# --- access control: denied puts and declarations -------------------------------------------


@pytest.mark.parametrize(
    ("intruder", "key", "subscriber"),
    [
        ("client-goal", "command", "robot"),  # the issue's case: a goal-only client commands
        ("client-goal", "state", "controller"),
        ("client-goal", "estop", "robot"),
        ("robot", "command", "robot"),  # a robot identity can put state, not command
        ("robot", "status", "client-goal"),
        ("operator", "goal", "controller"),
        ("operator", "command", "robot"),
        ("controller", "state", "controller"),
        ("intruder", "goal", "controller"),  # valid certificate, name not in any subject
    ],
)
def test_denied_put_is_never_delivered(
    open_as: OpenAs, stack: ExitStack, intruder: str, key: str, subscriber: str
) -> None:
    """A put outside the sender's role is dropped by the router, while the path is proven open.

    The allowed owner's put arrives first (so the subscriber's route exists), the denied put
    does not arrive within SILENCE_S, and an allowed put sent after it still arrives.
    """
    topic = f"taskctl/r1/{key}"
    inbox = subscribe(open_as(subscriber), topic, stack)
    owner, attacker = open_as(OWNER[key]), open_as(intruder)
    put_until_received(owner, topic, inbox, b"allowed-before")

    attacker.put(topic, b"denied")
    assert not wait_until(lambda: inbox.has(b"denied"), SILENCE_S)
    put_until_received(owner, topic, inbox, b"allowed-after")
    assert not inbox.has(b"denied")


def test_goal_client_cannot_fake_a_robot_token(open_as: OpenAs) -> None:
    """A goal client's liveliness token for a robot never reaches the controller."""
    client, controller, robot = open_as("client-goal"), open_as("controller"), open_as("robot")
    fake = client.liveliness().declare_token("taskctl/r2/alive/robot")
    real = robot.liveliness().declare_token("taskctl/r1/alive/robot")
    try:

        def alive() -> set[str]:
            replies = controller.liveliness().get("taskctl/*/alive/robot", timeout=1.0)
            return {str(r.ok.key_expr) for r in replies if r.ok is not None}

        assert wait_until(lambda: alive() == {"taskctl/r1/alive/robot"}, 5.0)
        assert not wait_until(lambda: "taskctl/r2/alive/robot" in alive(), SILENCE_S)
    finally:
        undeclare(fake)
        undeclare(real)


def test_goal_client_cannot_serve_a_fake_info(open_as: OpenAs) -> None:
    """Queries reach the controller's info queryable, never one declared by a goal client."""
    controller, client, operator = (
        open_as("controller"),
        open_as("client-goal"),
        open_as("operator"),
    )
    real = controller.declare_queryable("taskctl/r1/info", lambda q: q.reply(q.key_expr, b"real"))
    fake = client.declare_queryable("taskctl/r2/info", lambda q: q.reply(q.key_expr, b"fake"))
    try:

        def info(robot: str) -> list[bytes]:
            replies = operator.get(f"taskctl/{robot}/info", timeout=0.5)
            return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]

        assert wait_until(lambda: info("r1") == [b"real"], 5.0)
        assert info("r2") == []
    finally:
        undeclare(fake)
        undeclare(real)


def test_wildcard_subscriber_is_denied(open_as: OpenAs, stack: ExitStack) -> None:
    """A controller subscribing to taskctl/** gets nothing: only exact role keys are allowed."""
    wide = subscribe(open_as("controller"), "taskctl/**", stack)
    exact = subscribe(open_as("controller"), "taskctl/r1/goal", stack)
    put_until_received(open_as("client-goal"), "taskctl/r1/goal", exact, b"goal")
    assert not wait_until(lambda: bool(wide.payloads), SILENCE_S)


# --- the user/password alternative (router-secure.json5's comment) --------------------------


def test_usrpwd_identities_apply_the_same_policy(certs: Certs, tmp_path: Path) -> None:
    """TLS + user/password instead of mTLS: a wrong password is refused, roles still hold.

    Subjects by user name, rules and policies unchanged: the goal user's goal reaches the
    controller user; its command never reaches the robot user.
    """
    users = tmp_path / "users.txt"
    users.write_text("controller:c-pw\nrobot:r-pw\nclient-goal:g-pw\n")
    users.chmod(0o600)
    port = free_port()
    config = router_config(certs.ours, port)
    config.insert_json5(f"{TLS}/enable_mtls", "false")
    config.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    subjects = [{"id": role, "usernames": [role]} for role in CLIENT_FILES]
    config.insert_json5("access_control/subjects", json.dumps(subjects))

    def user_config(role: str, password: str) -> zenoh.Config:
        client = client_config(port, file=CLIENT_FILES[role], ca=certs.ours / "ca.crt", cert=None)
        client.insert_json5("transport/auth/usrpwd/user", json.dumps(role))
        client.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        return client

    with ExitStack() as stack:
        router = zenoh.open(config)
        stack.callback(close_session, router)
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            close_session(zenoh.open(user_config("client-goal", "wrong")))
        sessions = {}
        for role, password in [("controller", "c-pw"), ("robot", "r-pw"), ("client-goal", "g-pw")]:
            sessions[role] = zenoh.open(user_config(role, password))
            stack.callback(close_session, sessions[role])
        goals = subscribe(sessions["controller"], "taskctl/r1/goal", stack)
        commands = subscribe(sessions["robot"], "taskctl/r1/command", stack)
        put_until_received(sessions["client-goal"], "taskctl/r1/goal", goals, b"goal")
        put_until_received(sessions["controller"], "taskctl/r1/command", commands, b"command")
        sessions["client-goal"].put("taskctl/r1/command", b"denied")
        assert not wait_until(lambda: commands.has(b"denied"), SILENCE_S)
