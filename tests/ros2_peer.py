"""A ROS 2 arm on rmw_zenoh, played without ROS: rmw_zenohd plus a ros2_control arm.

Written from ros2/rmw_zenoh's source (liveliness_utils.cpp, attachment_helpers.cpp as of PR
#601, qos.cpp, rmw_publisher_data.cpp, rmw_subscription_data.cpp) and zenoh-cpp's
ext/serialization.hxx, not from taskctl: it uses `zenoh`, `rosbags` and `xxhash` directly,
so taskctl's wire code is checked against an independent reading of the same source.

- A Zenoh router listens on the endpoint (rmw_zenohd: mode router, multicast scouting off).
- A second session is the ROS process (rmw_zenoh's DEFAULT_RMW_ZENOH_SESSION_CONFIG: mode
  peer, connect to the router, gossip on, multicast off) with two nodes, like
  ros2_control's controller manager: `joint_state_broadcaster` publishes
  sensor_msgs/msg/JointState on /joint_states, `forward_velocity_controller` (or
  `forward_position_controller`) subscribes std_msgs/msg/Float64MultiArray on
  `<controller>/commands`. Each node and endpoint declares its liveliness token
  (liveliness_utils.cpp), entity ids counting from 0 across the context.
- The nodes' publisher and subscriber are zenoh-ext's AdvancedPublisher and
  AdvancedSubscriber with the options rmw_zenoh gives a VOLATILE topic, so taskctl's plain
  ones are checked against those.
- Data keys: `<domain>/<topic>/<pkg>::msg::dds_::<Name>_/<RIHS01 or TypeHashNotSupported>`.
- Every JointState carries the attachment (int64 seq from 1, int64 stamp [ns], 16-byte GID =
  XXH3-128 of the publisher's token, low half first), its bytes written here by hand as
  zenoh-cpp's `ext::Serializer` writes them for attachment_helpers.cpp (int64 little-endian;
  `std::array<uint8_t, 16>` as a sequence: LEB128 length, then the bytes). `--legacy-attachment`
  writes instead the keyed layout of rmw_zenoh before PR #601 (jazzy < 0.2.4, humble < 0.1.2):
  each value after its name as a length-prefixed string. A command sample without an
  attachment, or with one AttachmentData(bytes) cannot read (not int64, int64, a 16-byte
  sequence; trailing bytes are not looked at), is dropped and counted, as rmw_zenoh's
  subscription drops it (rmw_subscription_data.cpp); a command whose length is not the number
  of joints is ignored, as forward_command_controller ignores it.
- The arm integrates velocity commands (q += v·dt at its rate) or applies position commands
  (q = the last command at each of its ticks, the velocity it reports being the change of q
  over the tick, as joint_state_broadcaster reports a position-controlled joint's velocity).

Run: python tests/ros2_peer.py --listen tcp/127.0.0.1:PORT --joints a,b,c [...]. It prints
one line `ready` when its endpoints are declared, and on SIGINT/SIGTERM one JSON line of
statistics (commands taken, dropped without attachment, ignored, the last command, the largest
|value| of any command taken, the graph it saw); it puts the same statistics on
`ros2_peer/stats` every 50 ms. On SIGUSR1 it stops publishing JointState (a hung driver),
everything else goes on; `--silent` starts that way.
"""

from __future__ import annotations

import argparse
import json
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import xxhash
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

STORES = {
    "humble": Stores.ROS2_HUMBLE,
    "jazzy": Stores.ROS2_JAZZY,
    "kilted": Stores.ROS2_KILTED,
    "lyrical": Stores.ROS2_LYRICAL,
    "rolling": Stores.LATEST,
}
STATS_KEY = "ros2_peer/stats"
"""Where the peer puts its statistics every 50 ms (JSON), for tests that wait on them."""
QOS_DEFAULT_DEPTH_10 = "::,10:,:,:,,"  # reliable, volatile, keep last 10 vs rmw_zenoh's 42


def leb128(n: int) -> bytes:
    """An unsigned LEB128 varint (zenoh-ext's sequence and string lengths)."""
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def attachment(seq: int, stamp_ns: int, gid: bytes, legacy: bool = False) -> bytes:
    """attachment_helpers.cpp's serialize_to_zbytes (legacy: the keyed layout before #601)."""
    seq_b, stamp_b = struct.pack("<q", seq), struct.pack("<q", stamp_ns)
    gid_b = leb128(len(gid)) + gid
    if not legacy:
        return seq_b + stamp_b + gid_b

    def key(name: str) -> bytes:
        return leb128(len(name)) + name.encode()

    return (
        key("sequence_number")
        + seq_b
        + key("source_timestamp")
        + stamp_b
        + key("source_gid")
        + gid_b
    )


def read_attachment(raw: bytes) -> tuple[int, int, bytes]:
    """AttachmentData(const zenoh::Bytes &): int64, int64, std::array<uint8_t, 16>.

    Raises ValueError where zenoh-cpp's Deserializer throws (too short, a sequence length
    other than 16); bytes after the GID are not read.
    """
    if len(raw) < 17:
        raise ValueError("attachment too short")
    seq, stamp = struct.unpack_from("<qq", raw)
    length, shift, i = 0, 0, 16
    while True:
        if i >= len(raw):
            raise ValueError("truncated sequence length")
        byte = raw[i]
        i += 1
        length |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            break
    if length != 16 or len(raw) < i + 16:
        raise ValueError("Incorrect sequence size")
    return seq, stamp, raw[i : i + 16]


def dds(ros_type: str) -> str:
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def parse_token(key: str) -> dict[str, Any] | None:
    """A liveliness token as liveliness_utils.cpp Entity::make(keyexpr) reads it, or None.

    At least 9 parts, none empty, admin space @ros2_lv, entity NN/MP/MS/SS/SC; a non-node
    entity has 13 parts and a QoS part of 6 ':'-fields (history "kind,depth", deadline and
    lifespan "s,ns", liveliness "kind,s,ns"). The GID is XXH3-128 of the key, low half first.
    """
    parts = key.split("/")
    if len(parts) < 9 or any(not p for p in parts) or parts[0] != "@ros2_lv":
        return None
    if parts[5] not in ("NN", "MP", "MS", "SS", "SC"):
        return None
    entity: dict[str, Any] = {
        "zid": parts[2],
        "kind": parts[5],
        "node": parts[7].replace("%", "/").rstrip("/") + "/" + parts[8].replace("%", "/"),
        "gid": int(xxhash.xxh3_128_intdigest(key.encode())).to_bytes(16, "little").hex(),
    }
    if parts[5] != "NN":
        if len(parts) < 13:
            return None
        qos = parts[12].split(":")
        shape = [len(q.split(",")) for q in qos]
        if shape != [1, 1, 2, 2, 2, 3]:
            return None
        entity.update(
            topic=parts[9].replace("%", "/"),
            type=parts[10].replace("%", "/"),
            hash=parts[11],
            qos=parts[12],
        )
    return entity


class ArmPeer:
    """The router and the ROS side of one arm; `close()` ends both."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.joints: list[str] = args.joints.split(",")
        self.state_names: list[str] = (args.state_names or args.joints).split(",")
        n = len(self.joints)
        self.q = np.array([float(v) for v in args.q0.split(",")]) if args.q0 else np.zeros(n)
        self.qdot = np.zeros(n)
        self.effort = (
            np.array([float(v) for v in args.effort.split(",")]) if args.effort else np.zeros(n)
        )
        self.q_command: np.ndarray[Any, np.dtype[np.float64]] | None = None
        self.store = get_typestore(STORES[args.distro])
        self.hashes = args.distro != "humble"
        self.lock = threading.Lock()
        self.stats: dict[str, Any] = {
            "commands": 0,
            "no_attachment": 0,
            "bad_attachment": 0,
            "ignored": 0,
            "seqs": [],
            "gids": [],
            "last_command": None,
            "max_abs": 0.0,
            "states": 0,
        }
        router = zenoh.Config()
        router.insert_json5("mode", '"router"')
        router.insert_json5("listen/endpoints", json.dumps([args.listen]))
        router.insert_json5("scouting/multicast/enabled", "false")
        self.router = zenoh.open(router)
        ros = zenoh.Config()
        ros.insert_json5("mode", '"peer"')
        ros.insert_json5("connect/endpoints", json.dumps([args.listen]))
        ros.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        ros.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(ros)
        self.zid = str(self.session.zid())
        self.entities: list[Any] = []
        self.next_id = 0
        state_type = args.state_type
        self.state_key = self.key(args.joint_states, state_type)
        self.command_type = "std_msgs/msg/Float64MultiArray"
        self.command_key = self.key(args.command_topic, self.command_type)
        jsb = self.node("joint_state_broadcaster")
        self.state_token = self.endpoint(jsb, "MP", args.joint_states, state_type)
        self.gid = int(xxhash.xxh3_128_intdigest(self.state_token.encode())).to_bytes(16, "little")
        controller = args.command_topic.strip("/").split("/")[0]
        node = self.node(controller)
        self.endpoint(node, "MS", args.command_topic, self.command_type)
        # rmw_publisher_data.cpp / rmw_subscription_data.cpp: zenoh-ext's advanced publisher and
        # subscriber, default options for a VOLATILE topic, DROP unless KEEP_ALL
        self.publisher = zenoh.ext.declare_advanced_publisher(
            self.session,
            self.state_key,
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self.entities.append(self.publisher)
        self.entities.append(
            zenoh.ext.declare_advanced_subscriber(self.session, self.command_key, self.on_command)
        )
        self.graph: dict[str, dict[str, Any]] = {}
        self.invalid_tokens: list[str] = []
        self.entities.append(
            self.session.liveliness().declare_subscriber(
                f"@ros2_lv/{args.domain}/**", self.on_token, history=True
            )
        )
        self.seq = 1
        self.silent = threading.Event()  # SIGUSR1: stop publishing JointState (a dead driver)
        if args.silent:
            self.silent.set()

    def type_hash(self, ros_type: str) -> str:
        """The type-hash part of keys and tokens for this distribution."""
        return str(self.store.hash_rihs01(ros_type)) if self.hashes else "TypeHashNotSupported"

    def key(self, topic: str, ros_type: str) -> str:
        """The data key of `topic` (liveliness_utils.cpp TopicInfo)."""
        return f"{self.args.domain}/{topic.strip('/')}/{dds(ros_type)}/{self.type_hash(ros_type)}"

    def node(self, name: str) -> tuple[int, str]:
        """Declare a node's token; return (node id, name)."""
        nid = self.next_id
        self.next_id += 1
        token = f"@ros2_lv/{self.args.domain}/{self.zid}/{nid}/{nid}/NN/%/%/{name}"
        self.entities.append(self.session.liveliness().declare_token(token))
        return nid, name

    def endpoint(self, node: tuple[int, str], kind: str, topic: str, ros_type: str) -> str:
        """Declare a publisher (MP) or subscription (MS) token; return it."""
        eid = self.next_id
        self.next_id += 1
        nid, name = node
        token = (
            f"@ros2_lv/{self.args.domain}/{self.zid}/{nid}/{eid}/{kind}/%/%/{name}/"
            f"{topic.replace('/', '%')}/{dds(ros_type)}/{self.type_hash(ros_type)}/"
            f"{QOS_DEFAULT_DEPTH_10}"
        )
        self.entities.append(self.session.liveliness().declare_token(token))
        return token

    def on_command(self, sample: zenoh.Sample) -> None:
        """Take one command as rmw_zenoh and forward_command_controller would."""
        if sample.attachment is None:
            with self.lock:
                self.stats["no_attachment"] += 1
            return
        try:
            seq, _stamp, gid = read_attachment(sample.attachment.to_bytes())
        except ValueError:
            with self.lock:
                self.stats["bad_attachment"] += 1
            return
        msg: Any = self.store.deserialize_cdr(sample.payload.to_bytes(), self.command_type)
        data: np.ndarray[Any, np.dtype[np.float64]] = np.asarray(msg.data, dtype=np.float64)
        with self.lock:
            if data.shape != (len(self.joints),):
                self.stats["ignored"] += 1
                return
            self.stats["commands"] += 1
            self.stats["seqs"].append(int(seq))
            if bytes(gid).hex() not in self.stats["gids"]:
                self.stats["gids"].append(bytes(gid).hex())
            self.stats["last_command"] = data.tolist()
            self.stats["max_abs"] = max(self.stats["max_abs"], float(np.max(np.abs(data))))
            if self.args.interface == "velocity":
                self.qdot = data
            else:
                self.q_command = data.copy()

    def on_token(self, sample: zenoh.Sample) -> None:
        """Record the graph as rmw_zenoh's graph cache parses it (Entity::make(keyexpr)).

        Other processes' entities only; a withdrawn token stays, marked `gone`.
        """
        key = str(sample.key_expr)
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                if key in self.graph:
                    self.graph[key]["gone"] = True
                return
            entity = parse_token(key)
            if entity is None:
                self.invalid_tokens.append(key)
            elif entity["zid"] != self.zid:
                self.graph[key] = entity

    def state_payload(self) -> bytes:
        """The CDR of the current state, names in the /joint_states order."""
        t = time.time_ns()
        order = [self.joints.index(n) if n in self.joints else 0 for n in self.state_names]
        if self.args.state_type != "sensor_msgs/msg/JointState":
            m = self.store.types[self.args.state_type]
            layout = self.store.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
            return bytes(
                self.store.serialize_cdr(
                    m(layout=layout, data=self.q[order]), self.args.state_type
                )
            )
        js = self.store.types["sensor_msgs/msg/JointState"]
        header = self.store.types["std_msgs/msg/Header"]
        stamp = self.store.types["builtin_interfaces/msg/Time"]
        msg = js(
            header=header(stamp=stamp(sec=t // 10**9, nanosec=t % 10**9), frame_id=""),
            name=self.state_names,
            position=self.q[order].copy(),
            velocity=self.qdot[order].copy(),
            effort=self.effort[order].copy(),
        )
        return bytes(self.store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))

    def run(self, stop: threading.Event) -> None:
        """Integrate and publish at the rate until `stop`."""
        period = 1.0 / self.args.rate
        started = time.monotonic()
        last = started
        next_stats = started
        while not stop.wait(period):
            now = time.monotonic()
            if now >= next_stats:  # for the tests: the statistics so far, on the router
                self.router.put(STATS_KEY, json.dumps(self.snapshot()))
                next_stats = now + 0.05
            with self.lock:
                if self.args.interface == "velocity":
                    self.q = self.q + self.qdot * (now - last)
                elif self.q_command is not None:
                    self.qdot = (self.q_command - self.q) / max(now - last, 1e-6)
                    self.q = self.q_command.copy()
                payload = self.state_payload()
            last = now
            if self.silent.is_set():
                continue
            raw = attachment(self.seq, time.time_ns(), self.gid, self.args.legacy_attachment)
            self.seq += 1
            self.publisher.put(payload, attachment=raw)
            self.stats["states"] += 1

    def snapshot(self) -> dict[str, Any]:
        """The statistics, the arm's q and the graph it saw, JSON-ready."""
        with self.lock:
            return dict(
                self.stats,
                q=self.q.tolist(),
                graph=sorted(self.graph.values(), key=lambda e: (e["kind"], e.get("topic", ""))),
                invalid_tokens=list(self.invalid_tokens),
            )

    def close(self) -> None:
        """Close the ROS session and the router."""
        self.session.close()  # type: ignore[no-untyped-call]
        self.router.close()  # type: ignore[no-untyped-call]


class PeerProcess:
    """This script as a subprocess, for the tests: wait_ready(), then stop() → statistics."""

    def __init__(self, *args: str) -> None:
        self.popen = subprocess.Popen(
            [sys.executable, __file__, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.endpoint = args[list(args).index("--listen") + 1]
        self._observer: zenoh.Session | None = None
        self._latest: dict[str, Any] | None = None

    def _on_stats(self, sample: zenoh.Sample) -> None:
        self._latest = json.loads(sample.payload.to_bytes())

    def go_silent(self) -> None:
        """SIGUSR1: the arm stops publishing JointState from now on."""
        self.popen.send_signal(signal.SIGUSR1)

    def wait_for(self, condition: Any, timeout_s: float = 10.0) -> bool:
        """Poll the peer's live statistics until `condition(stats)` holds (bounded)."""
        if self._observer is None:
            config = zenoh.Config()
            config.insert_json5("mode", '"client"')
            config.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
            config.insert_json5("scouting/multicast/enabled", "false")
            self._observer = zenoh.open(config)
            self._observer.declare_subscriber(STATS_KEY, self._on_stats)
        deadline = time.monotonic() + timeout_s
        while True:
            latest = self._latest
            if latest is not None and condition(latest):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)

    def latest(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """The peer's latest live statistics (waits, bounded, for the first)."""
        if not self.wait_for(lambda _: True, timeout_s):
            raise AssertionError("ros2 peer put no statistics: " + "\n".join(self.lines))
        assert self._latest is not None
        return self._latest

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        """Block until the peer printed `ready` (bounded); raise with its output if it died."""
        deadline = time.monotonic() + timeout_s
        while "ready" not in self.lines:
            if self.popen.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("ros2 peer did not start: " + "\n".join(self.lines))
            time.sleep(0.02)

    def stop(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """SIGINT, wait (SIGKILL after timeout_s); the statistics line it printed."""
        if self._observer is not None:
            self._observer.close()  # type: ignore[no-untyped-call]
            self._observer = None
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        try:
            self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self._reader.join(timeout_s)
        if self.popen.stdout is not None:
            self.popen.stdout.close()
        for line in reversed(self.lines):
            if line.startswith("{"):
                stats: dict[str, Any] = json.loads(line)
                return stats
        raise AssertionError(
            f"ros2 peer (exit {self.popen.returncode}) printed no statistics: "
            + "\n".join(self.lines)
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", required=True, help="the router's endpoint (rmw_zenohd)")
    p.add_argument("--joints", required=True, help="the controller's joints, in command order")
    p.add_argument("--state-names", help="names in /joint_states, in its order (default joints)")
    p.add_argument("--q0", help="initial joint positions, comma-separated")
    p.add_argument("--distro", default="jazzy", choices=sorted(STORES))
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--interface", default="velocity", choices=("velocity", "position"))
    p.add_argument("--joint-states", default="/joint_states")
    p.add_argument("--command-topic", default="/forward_velocity_controller/commands")
    p.add_argument("--state-type", default="sensor_msgs/msg/JointState")
    p.add_argument("--rate", type=float, default=100.0, help="state rate [Hz]")
    p.add_argument("--silent", action="store_true", help="publish no JointState (as SIGUSR1)")
    p.add_argument("--effort", help="the efforts it reports, in --joints order (default zeros)")
    p.add_argument(
        "--legacy-attachment",
        action="store_true",
        help="attach JointStates in the keyed layout of rmw_zenoh before PR #601",
    )
    args = p.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    peer = ArmPeer(args)
    signal.signal(signal.SIGUSR1, lambda *_: peer.silent.set())
    try:
        print("ready", flush=True)
        peer.run(stop)
    finally:
        # the statistics first: a Zenoh close can take seconds on a busy machine (or time out)
        print(json.dumps(peer.snapshot()), flush=True)
        peer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
