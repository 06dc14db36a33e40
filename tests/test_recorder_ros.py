"""Integration tests of the ``recorder`` node: real processes, real rclpy and Fast DDS, on the
isolated ROS domain of ``conftest.py``. A test publisher process publishes N messages per
topic at 1 kHz and writes down the send time of each; the recorder records them; the bag is
then read back with our reader and with ``rosbags``."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

from seat_common.bag import BagReader, bag_info, read_metadata
from seatstack.errors import BagError

pytestmark = pytest.mark.ros

RATE_HZ = 1000.0

PUBLISHER = r'''
import json, sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import Imu, JointState

prefix, n, rate, out = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
kinds = sys.argv[5].split(",")
ack_timeout_s = float(sys.argv[6])
rclpy.init()
node = rclpy.create_node("test_publisher")
# A deep writer history: a reliable KEEP_LAST writer drops what a lagging reader has not yet
# acknowledged once its history is full, and this machine may starve the recorder briefly.
reliable = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
latched = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
table = {"imu": (Imu, reliable), "vec": (Vector3Stamped, latched), "joint": (JointState, reliable)}
pubs = [(f"{prefix}/{k}", node.create_publisher(table[k][0], f"{prefix}/{k}", table[k][1]),
         table[k][0]()) for k in kinds]
deadline = time.monotonic() + 30.0
while any(p.get_subscription_count() == 0 for _, p, _ in pubs):
    if time.monotonic() > deadline:
        print("NO SUBSCRIBER", flush=True)
        sys.exit(3)
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.3)
print("START", flush=True)
stamps = {name: [] for name, _, _ in pubs}
t0 = time.monotonic()
for i in range(n):
    for name, pub, msg in pubs:
        msg.header.frame_id = str(i)
        now = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        stamps[name].append(now)
        pub.publish(msg)
    delay = t0 + (i + 1) / rate - time.monotonic()
    if delay > 0:
        time.sleep(delay)
acked = ack_timeout_s > 0 and all(p.wait_for_all_acked(Duration(seconds=ack_timeout_s))
                                  for _, p, _ in pubs)
with open(out, "w") as fh:
    json.dump(stamps, fh)
print("DONE", acked, flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def start_publisher(procs, tmp_path: Path, prefix: str, n: int, kinds: str,
                    ack_timeout_s: float = 5.0):
    """Publish n messages per topic at RATE_HZ; then wait until every subscriber acknowledged
    them (reliable QoS), up to ack_timeout_s (0: do not wait)."""
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    out = tmp_path / "stamps.json"
    proc = procs.python(str(script), prefix, str(n), str(RATE_HZ), str(out), kinds,
                        str(ack_timeout_s))
    return proc, out


def start_recorder(procs, bag_dir: Path, topics: list[str], *params: str):
    args = ["-m", "seat_telemetry.nodes.recorder_node", "--ros-args", "-p", f"bag_dir:={bag_dir}",
            "-p", f"topics:={json.dumps(topics)}"]
    for p in params:
        args += ["-p", p]
    return procs.python(*args)


def wait(proc, timeout_s: float) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, out, err


def frames(bag_dir: Path, topic: str) -> list[int]:
    reader = BagReader(bag_dir)
    return [int(d.header.frame_id) for _, d in reader.decoded([topic])]


def test_take_raw_seam():
    """The recorder drains subscriptions with rclpy's Subscription.handle.take_message
    (through ``take_raw``); this fails loudly if a new rclpy changes it."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    from seat_telemetry.nodes.recorder_node import take_raw

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("seam_probe", context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Imu, "/seam/imu", qos)
        sub = node.create_subscription(Imu, "/seam/imu", lambda m, i: None, qos, raw=True)
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        for i in range(3):
            msg = Imu()
            msg.header.frame_id = f"f{i}"
            pub.publish(msg)
        got = []
        while len(got) < 3 and time.monotonic() < deadline:
            taken = take_raw(sub)
            if taken is None:
                time.sleep(0.01)
                continue
            got.append(taken)
        assert len(got) == 3
        for i, (data, info) in enumerate(got):
            assert isinstance(data, bytes)
            assert deserialize_message(data, Imu).header.frame_id == f"f{i}"
            assert info["source_timestamp"] > 0 and info["received_timestamp"] > 0
            assert info["received_timestamp"] >= info["source_timestamp"]
            assert info["publication_sequence_number"] == i + 1
        assert take_raw(sub) is None
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_sigint_after_publisher_finishes_gives_a_complete_exact_bag(procs, tmp_path):
    n = 2000
    bag_dir = tmp_path / "bag_a"
    rec = start_recorder(procs, bag_dir, ["/a/imu:sensor_msgs/msg/Imu", "/a/vec",
                                          "/a/joint:sensor_msgs/msg/JointState"],
                         "chunk_duration:=0.5")
    pub, stamps_file = start_publisher(procs, tmp_path, "/a", n, "imu,vec,joint")
    code, out, err = wait(pub, 40)
    assert code == 0 and "DONE True" in out, (out, err)
    os.killpg(rec.pid, signal.SIGINT)
    code, out, err = wait(rec, 20)
    assert code == 0, err
    assert "closed" in err

    info = bag_info(bag_dir)  # complete: summaries readable, metadata final
    assert info.topic_counts == {"/a/imu": n, "/a/vec": n, "/a/joint": n}, err
    assert read_metadata(bag_dir).custom_data is None
    stamps = json.loads(stamps_file.read_text())
    reader = BagReader(bag_dir)
    for topic in ("/a/imu", "/a/vec", "/a/joint"):
        got = list(reader.decoded([topic]))
        assert [int(d.header.frame_id) for _, d in got] == list(range(n))
        for (msg, _), sent_ns in zip(got, stamps[topic]):
            # publish_time is the DDS source timestamp, log_time the receive time
            assert sent_ns <= msg.publish_time_ns <= msg.log_time_ns
    with AnyReader([bag_dir]) as ar:
        assert sum(1 for _ in ar.messages()) == 3 * n
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in ar.connections}
    assert qos["/a/vec"].durability.name == "TRANSIENT_LOCAL"
    assert qos["/a/imu"].reliability.name == "RELIABLE"
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in meta["topics_with_message_count"]}
    assert all(h.startswith("RIHS01_") for h in hashes.values())


class DiagnosticsProbe:
    """Listens to /diagnostics in this process (its own rclpy context) for the recorder."""

    def __init__(self, bag_dir: Path) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("diagnostics_probe", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.latest: dict[str, str] | None = None
        self.count = 0
        name = f"recorder: {bag_dir}"

        def on_diag(msg) -> None:
            for status in msg.status:
                if status.name == name:
                    self.latest = {kv.key: kv.value for kv in status.values}
                    self.count += 1

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

    def wait_for(self, predicate, timeout_s: float) -> dict[str, str]:
        """Spin until a new recorder status satisfies ``predicate``; return its values."""
        deadline = time.monotonic() + timeout_s
        seen = self.count
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if self.count != seen:
                seen = self.count
                if predicate(self.latest):
                    return self.latest
        raise AssertionError(f"no matching recorder diagnostics within {timeout_s} s: "
                             f"{self.latest}")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)


def _chunk_compressions(data: bytes) -> set[str]:
    """The compression names of the Chunk records (opcode 0x06) an MCAP file's data holds;
    a chunk cut short by the kill is skipped."""
    kinds, pos = set(), 8
    while pos + 9 <= len(data):
        op, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if pos + 9 + length > len(data):
            break
        if op == 0x06:           # Chunk: start, end, uncompressed size, crc, compression
            n = int.from_bytes(data[pos + 9 + 28:pos + 9 + 32], "little")
            kinds.add(data[pos + 9 + 32:pos + 9 + 32 + n].decode())
        pos += 9 + length
    return kinds


def test_sigkill_mid_run_then_recover_loses_at_most_one_chunk(procs, tmp_path):
    n, chunk_s = 2500, 0.3
    topics = ("/b/imu", "/b/vec")
    bag_dir = tmp_path / "bag_b"
    probe = DiagnosticsProbe(bag_dir)
    try:
        rec = start_recorder(procs, bag_dir, list(topics), f"chunk_duration:={chunk_s}")
        pub, stamps_file = start_publisher(procs, tmp_path, "/b", n, "imu,vec",
                                           ack_timeout_s=0)
        assert pub.stdout.readline().strip() == "START"
        # Kill right after a status that says >= 0.3 s per topic is already on disk.
        status = probe.wait_for(
            lambda v: all(int(v.get(f"{t} on disk", 0)) >= 300 for t in topics), 20.0)
        kill_ns = time.time_ns()
        os.killpg(rec.pid, signal.SIGKILL)
        rec.wait(10)
    finally:
        probe.close()
    assert status["drops"] == "0"
    code, out, err = wait(pub, 40)
    assert code == 0, (out, err)
    stamps = json.loads(stamps_file.read_text())

    with pytest.raises(BagError, match=f"seatstack bag recover {bag_dir}"):
        bag_info(bag_dir)
    # the default preset compresses: the chunks the kill left behind are zstd
    left = next(bag_dir.glob("*.mcap")).read_bytes()
    kinds = _chunk_compressions(left)
    assert kinds and kinds == {"zstd"}, kinds
    cli = subprocess.run([sys.executable, "-m", "seatstack.cli", "bag", "recover",
                          str(bag_dir)], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert "rebuilt" in cli.stdout
    assert list(bag_dir.glob("*.mcap.corrupt"))  # the original is kept

    # Everything the recorder reported as on disk before the kill is recovered; what is
    # lost is only the open chunk, which spans < chunk_s of log (receive) time. The number
    # of messages in that span depends on how DDS delivered them, so it is printed, not
    # asserted.
    info = bag_info(bag_dir)
    for topic in topics:
        on_disk = int(status[f"{topic} on disk"])
        written_before_kill = int(status[f"{topic} messages"])
        sent_before_kill = sum(1 for s in stamps[topic] if s < kill_ns)
        got = frames(bag_dir, topic)
        assert 0 < on_disk <= written_before_kill
        assert got == list(range(len(got)))  # a gap-free prefix of what was published
        assert on_disk <= len(got) <= sent_before_kill
        assert info.topic_counts[topic] == len(got)
        print(f"{topic}: sent before kill {sent_before_kill}, on disk at the last status "
              f"{on_disk}, recovered {len(got)}, lost {sent_before_kill - len(got)}")
    with AnyReader([bag_dir]) as ar:
        assert sum(1 for _ in ar.messages()) == info.message_count


def test_split_by_duration_lists_every_file(procs, tmp_path):
    n = 2500
    bag_dir = tmp_path / "bag_c"
    rec = start_recorder(procs, bag_dir, ["/c/imu", "/c/joint"], "max_bag_duration:=1",
                         "chunk_duration:=0.2")
    pub, _ = start_publisher(procs, tmp_path, "/c", n, "imu,joint")
    code, out, err = wait(pub, 40)
    assert code == 0 and "DONE True" in out, (out, err)
    os.killpg(rec.pid, signal.SIGTERM)
    code, out, err = wait(rec, 20)
    assert code == 0, err

    meta = read_metadata(bag_dir)
    names = sorted((p.name for p in bag_dir.glob("*.mcap")),
                   key=lambda s: int(s.rsplit("_", 1)[1].split(".")[0]))
    assert len(names) >= 3 and meta.relative_file_paths == names
    assert [f.message_count for f in bag_info(bag_dir).files] == [
        f.message_count for f in meta.files]
    assert sum(f.message_count for f in meta.files) == 2 * n == meta.message_count, err
    for f in meta.files:
        assert f.duration_ns <= 1_000_000_000
    assert frames(bag_dir, "/c/imu") == list(range(n))
    with AnyReader([bag_dir]) as ar:
        assert sum(1 for _ in ar.messages()) == 2 * n


def test_recorder_refuses_a_non_empty_bag_dir(procs, tmp_path):
    bag_dir = tmp_path / "used"
    bag_dir.mkdir()
    (bag_dir / "used_0.mcap").write_bytes(b"recorded data")
    rec = start_recorder(procs, bag_dir, ["/d/imu"])
    code, out, err = wait(rec, 30)
    assert code == 2
    assert "ERROR: " in err and "not empty" in err and "Traceback" not in err
    assert (bag_dir / "used_0.mcap").read_bytes() == b"recorded data"


#: boundary values of the recorder's numeric parameters (ints for the float ones too: a
#: params file or ``-p max_bag_duration:=1`` gives an integer)
BOUNDARIES = [("max_bag_size", v) for v in (-1, 0, 1, 1023, 1024)] + [
    ("max_bag_duration", v) for v in (-0.5, 0.0, 0.5, 1)] + [
    ("chunk_duration", v) for v in (0.0, 0.0005, 0.001, 0.5, 1)]


def test_node_and_launcher_accept_the_same_recorder_parameters(tmp_path):
    """The launcher validates a params file with the recorder's specs before anything starts
    (``build_params``); the node must accept exactly what the launcher accepts, and its
    declared descriptors must be those specs (read-only, same ranges)."""
    import rclpy

    from seatstack.launch.graph import NODES, RunOptions, build_params, node_specs
    from seat_telemetry.nodes.recorder_node import RecorderNode

    specs = node_specs(next(n for n in NODES if n.name == "recorder"))
    context = rclpy.Context()
    rclpy.init(context=context, args=["recorder_probe"])
    disagree, verdicts = [], []
    try:
        for i, (name, value) in enumerate([(None, None)] + BOUNDARIES):
            params = {} if name is None else {name: value}
            try:
                build_params(RunOptions(extra={"recorder": params}))
                launcher = "accepts"
            except ValueError as exc:
                launcher = f"rejects ({exc})"
            cli = ["--ros-args", "-p", f"bag_dir:={tmp_path / f'bag{i}'}",
                   "-p", "topics:=['/probe/none']"]
            if name is not None:
                cli += ["-p", f"{name}:={value}"]
            try:
                node = RecorderNode(context=context, cli_args=cli)
            except ValueError as exc:
                verdict = f"rejects ({exc})"
            else:
                verdict = "accepts"
                if name is None:       # the defaults: compare the declared descriptors
                    for spec in specs:
                        d = node.describe_parameter(spec.name)
                        ranges = list(d.floating_point_range) + list(d.integer_range)
                        got = (ranges[0].from_value if ranges else None,
                               ranges[0].to_value if ranges and spec.hi is not None else None)
                        if not d.read_only or got != (spec.lo, spec.hi):
                            disagree.append(f"{spec.name}: launcher range {spec.lo}..{spec.hi}"
                                            f", node declares {got[0]}..{got[1]}"
                                            f"{'' if d.read_only else ', not read-only'}")
                node.close()
                node.destroy_node()
            verdicts.append(f"{name}={value!r}: launcher {launcher}, node {verdict}")
            if launcher.startswith("accepts") != verdict.startswith("accepts"):
                disagree.append(verdicts[-1])
    finally:
        rclpy.shutdown(context=context)
    print("\n".join(verdicts))
    assert not disagree, "launcher and node disagree:\n" + "\n".join(disagree)
