"""CDR payloads of the two message types taskctl exchanges with ros2_control, via rosbags.

sensor_msgs/msg/JointState (in: the arm's measured state) and std_msgs/msg/Float64MultiArray
(out: forward_command_controller's command). Payloads are plain little-endian CDR with the
4-byte encapsulation header 00 01 00 00, as rmw_zenoh sends them. rosbags does the
(de)serialization; this module only maps messages to numpy arrays and names bad payloads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.serde import SerdeError

from taskctl.errors import MessageError
from taskctl.link.ros2.names import FLOAT64_MULTI_ARRAY, JOINT_STATE, Distro, typestore

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class JointStateMsg:
    """A decoded JointState: names, per-name arrays, the header stamp.

    position [rad or m], velocity [rad/s or m/s], effort [N·m or N], each empty when the
    publisher leaves it empty; stamp_ns: the header stamp [ns since the epoch].
    """

    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray
    stamp_ns: int


class Codec:
    """Serialize and deserialize JointState and Float64MultiArray for one distribution."""

    def __init__(self, d: Distro) -> None:
        self.distro = d
        store = typestore(d)
        self._store = store
        self._joint_state = store.types[JOINT_STATE]
        self._header = store.types["std_msgs/msg/Header"]
        self._time = store.types["builtin_interfaces/msg/Time"]
        self._multi_array = store.types[FLOAT64_MULTI_ARRAY]
        self._layout = store.types["std_msgs/msg/MultiArrayLayout"]

    def encode_joint_state(
        self,
        names: tuple[str, ...] | list[str],
        position: FloatArray,
        velocity: FloatArray,
        effort: FloatArray,
        stamp_ns: int,
    ) -> bytes:
        """The CDR bytes of a JointState stamped `stamp_ns` [ns since the epoch]."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        msg = self._joint_state(
            header=self._header(stamp=self._time(sec=sec, nanosec=nanosec), frame_id=""),
            name=list(names),
            position=np.asarray(position, dtype=np.float64),
            velocity=np.asarray(velocity, dtype=np.float64),
            effort=np.asarray(effort, dtype=np.float64),
        )
        return bytes(self._store.serialize_cdr(msg, JOINT_STATE))

    def decode_joint_state(self, payload: bytes, where: str) -> JointStateMsg:
        """The JointState in `payload`; raise MessageError naming `where` if it is not one.

        Every position, velocity and effort given must be finite, and each non-empty array
        must have one entry per name.
        """
        msg = self._decode(payload, JOINT_STATE, where)
        names = tuple(msg.name)
        position, velocity, effort = (
            np.asarray(msg.position, dtype=np.float64),
            np.asarray(msg.velocity, dtype=np.float64),
            np.asarray(msg.effort, dtype=np.float64),
        )
        for field, value in (("position", position), ("velocity", velocity), ("effort", effort)):
            if value.size not in (0, len(names)):
                raise MessageError(field, f"{value.size} values for {len(names)} names", key=where)
            if not np.isfinite(value).all():
                raise MessageError(field, "not every value is finite", key=where)
        stamp = msg.header.stamp
        return JointStateMsg(
            names, position, velocity, effort, int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        )

    def encode_multi_array(self, values: FloatArray) -> bytes:
        """The CDR bytes of a Float64MultiArray holding `values` (empty layout, offset 0)."""
        data = np.asarray(values, dtype=np.float64)
        if not np.all(np.isfinite(data)):
            raise MessageError("data", "not every value is finite", key=FLOAT64_MULTI_ARRAY)
        msg = self._multi_array(layout=self._layout(dim=[], data_offset=0), data=data)
        return bytes(self._store.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))

    def decode_multi_array(self, payload: bytes, where: str) -> FloatArray:
        """The data of the Float64MultiArray in `payload`; raise MessageError if not one."""
        msg = self._decode(payload, FLOAT64_MULTI_ARRAY, where)
        data = np.asarray(msg.data, dtype=np.float64)
        if not all(math.isfinite(v) for v in data):
            raise MessageError("data", "not every value is finite", key=where)
        return data

    def _decode(self, payload: bytes, ros_type: str, where: str) -> Any:
        if len(payload) < 4 or payload[:4] != b"\x00\x01\x00\x00":
            raise MessageError(
                "payload", "not little-endian plain CDR (header 00 01 00 00)", key=where
            )
        try:
            return self._store.deserialize_cdr(payload, ros_type)
        except (SerdeError, ValueError, IndexError) as exc:
            raise MessageError("payload", f"not a {ros_type}: {exc}", key=where) from exc
