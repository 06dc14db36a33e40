"""The reference decoder of a run's bag: every message through rclpy's
``deserialize_message`` (the tests compare the analysis' own decoder with it)."""
from __future__ import annotations

import importlib

import numpy as np

from seat_analysis.extract import (METRIC_ROLES, RunData, _finish, _ns, _set_applied,
                                   load_run)
from seat_common.interfaces import CMD_FALLBACK_LQR, CMD_NOTICE_PASSIVE

__all__ = ["load_run_rclpy", "rclpy_decoder"]


def _msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _diag_status(s) -> dict:
    level = s.level
    level = int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
    return {"name": s.name, "level": level, "message": s.message,
            "hardware_id": s.hardware_id, "values": {kv.key: kv.value for kv in s.values}}


def load_run_rclpy(path, remap=None, require_imu=True, **kw) -> RunData:
    """:func:`seat_analysis.extract.load_run` with the rclpy decoder."""
    return load_run(path, remap, require_imu, decoder=rclpy_decoder, **kw)


def rclpy_decoder(reader, d: RunData, roles: dict, progress) -> None:
    """The reference decoder: every message through rclpy's deserialize_message."""
    from rclpy.serialization import deserialize_message
    by_topic = {t: r for r, t in roles.items()}
    imu_t, acc, st_ns, st_log, st_pub, xs, tyre, c_ns, c_log, c_pub, us = ([] for _ in range(11))
    notices, fallbacks = [], []
    imu_log, imu_pub, ty_ns, ty_f = [], [], [], []
    ap = ([], [], [], [])
    frames: list[str] = []
    metrics: dict[str, tuple[list, list]] = {}
    classes = {t: _msg_class(ty) for t, ty in d.topics.items() if t in by_topic}
    for m in reader.messages(list(classes)):
        role = by_topic[m.topic]
        msg = deserialize_message(m.data, classes[m.topic])
        if role == "imu":
            imu_t.append(_ns(msg.header.stamp))
            imu_log.append(m.log_time_ns)
            imu_pub.append(m.publish_time_ns)
            acc.append(msg.linear_acceleration.z)
            d.imu_frame = msg.header.frame_id
            if d.imu_frame not in frames:
                frames.append(d.imu_frame)
        elif role == "state":
            p, v, e = msg.position, msg.velocity, msg.effort
            if len(p) < 3 or len(v) < 3 or len(e) < 3:
                d.state_malformed += 1
                continue
            st_ns.append(_ns(msg.header.stamp))
            st_log.append(m.log_time_ns)
            st_pub.append(m.publish_time_ns)
            xs.append((p[0], v[0], p[1], v[1], p[2], v[2], e[0]))
            tyre.append(e[2])
        elif role == "command":
            c_ns.append(_ns(msg.header.stamp))
            c_log.append(m.log_time_ns)
            c_pub.append(m.publish_time_ns)
            us.append(msg.vector.z)
            notices.append(msg.vector.x == CMD_NOTICE_PASSIVE)
            fallbacks.append(msg.vector.y == CMD_FALLBACK_LQR)
        elif role == "applied":
            for lst, v in zip(ap, (_ns(msg.header.stamp), msg.vector.z, msg.vector.x,
                                   msg.vector.y)):
                lst.append(v)
        elif role == "tyre":
            ty_ns.append(_ns(msg.header.stamp))
            ty_f.append(msg.wrench.force.z)
        elif role == "diagnostics":
            for s in msg.status:
                d.diagnostics.append((m.log_time_ns, _diag_status(s)))
        elif role in METRIC_ROLES:
            lst = metrics.setdefault(role, ([], []))
            lst[0].append(m.log_time_ns)
            lst[1].append(msg.data)
    d.imu_frames = frames
    d.imu_log_ns = np.array(imu_log, dtype=np.int64)
    d.imu_publish_ns = np.array(imu_pub, dtype=np.int64)
    d.state_log_ns = np.array(st_log, dtype=np.int64)
    d.state_publish_ns = np.array(st_pub, dtype=np.int64)
    d.tyre_dyn = np.array(tyre, dtype=float)
    d.tyre_stamp_ns = np.array(ty_ns, dtype=np.int64)
    d.tyre_force_n = np.array(ty_f, dtype=float)
    d.cmd_log_ns = np.array(c_log, dtype=np.int64)
    d.cmd_publish_ns = np.array(c_pub, dtype=np.int64)
    d.u = np.array(us, dtype=float)
    d.cmd_notice = np.array(notices, dtype=bool)
    d.cmd_fallback = np.array(fallbacks, dtype=bool)
    _set_applied(d, np.array(ap[0], dtype=np.int64), np.array(ap[1], dtype=float),
                 np.array(ap[2], dtype=float), np.array(ap[3], dtype=float))
    _finish(d, imu_t, acc, st_ns, xs, c_ns, metrics)
