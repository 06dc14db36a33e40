"""Unit tests of seat_common.bag: rosbag2 MCAP layout, metadata, schemas, splitting, crash
recovery and bad inputs. Messages are real ``rclpy.serialization`` CDR; the bags are read back
by two independent readers (``rosbags`` and ``mcap`` + ``mcap_ros2``) and by ours."""
from __future__ import annotations

import io
import os
import shutil
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Vector3Stamped
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Chunk, Header, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from seat_common.bag import (BagReader, BagWriter, QosProfile, bag_info, format_info,
                           message_definition, offered_qos_yaml, read_metadata, recover,
                           type_description_hash)
import zstandard

from seat_common.bag._mcapfile import STORAGE_PRESETS, finish_open_chunk, storage_preset
from seat_common.bag.metadata import STATE_KEY
from seat_common.bag.qos import INFINITE_NS, adapt_request_to_offers, parse_offered_qos
from seatstack.cli import main as cli_main
from seatstack.errors import BagError

T0 = 1_700_000_000_000_000_000  # ns since the epoch
MS = 1_000_000


def imu(i: int) -> Imu:
    m = Imu()
    m.header.frame_id = f"imu{i}"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(T0 + i * MS, 10**9)
    m.linear_acceleration.z = 9.81 + 0.001 * i
    m.angular_velocity.x = -0.5 * i
    m.orientation.w = 1.0
    m.orientation_covariance[4] = float(i)
    return m


def vec(i: int) -> Vector3Stamped:
    m = Vector3Stamped()
    m.header.frame_id = "seat"
    m.vector.x, m.vector.y, m.vector.z = float(i), -float(i), 0.25 * i
    return m


def diag(i: int) -> DiagnosticArray:
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name=f"n{i}", message="m",
                              hardware_id="hw", values=[KeyValue(key="k", value=str(i))])
    return DiagnosticArray(status=[status])


def write_bag(path: Path, n: int = 200, **kw) -> BagWriter:
    bag = BagWriter(path, **kw).open()
    a = bag.add_topic("/seat/imu", "sensor_msgs/msg/Imu",
                      offered_qos=[QosProfile(reliability="best_effort", depth=1)])
    b = bag.add_topic("/seat/vec", "geometry_msgs/msg/Vector3Stamped")
    for i in range(n):
        bag.write(a, serialize_message(imu(i)), T0 + i * MS, T0 + i * MS - 1000)
        bag.write(b, serialize_message(vec(i)), T0 + i * MS + 500, T0 + i * MS)
    return bag


# -- schemas -----------------------------------------------------------------------------------
def _share() -> Path:
    return Path(sys.prefix) / "share"


def test_imu_schema_is_msg_text_then_dependencies_in_rosbag2_order():
    text = message_definition("sensor_msgs/msg/Imu")
    parts = text.split("\n" + "=" * 80 + "\n")
    assert parts[0] == (_share() / "sensor_msgs/msg/Imu.msg").read_text()
    names = [p.split("\n", 1)[0] for p in parts[1:]]
    assert names == ["MSG: geometry_msgs/Quaternion", "MSG: geometry_msgs/Vector3",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    for part in parts[1:]:
        head, body = part.split("\n", 1)
        pkg, name = head[len("MSG: "):].split("/")
        assert body == (_share() / pkg / "msg" / f"{name}.msg").read_text()


def test_diagnostic_array_schema_includes_nested_and_same_package_types():
    text = message_definition("diagnostic_msgs/DiagnosticArray")  # pkg/Type form accepted
    heads = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert text.count("=" * 80) == 4


def test_unknown_type_is_a_bag_error_naming_it():
    with pytest.raises(BagError, match="no_such_msgs/msg/Thing"):
        message_definition("no_such_msgs/msg/Thing")
    with pytest.raises(BagError, match="not understood"):
        message_definition("Imu")


def test_type_hash_from_installed_description():
    assert type_description_hash("sensor_msgs/msg/Imu").startswith("RIHS01_")
    assert type_description_hash("no_such_msgs/msg/Thing") == ""


# -- QoS ---------------------------------------------------------------------------------------
JAZZY_QOS = """- history: keep_last
  depth: 10
  reliability: best_effort
  durability: transient_local
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 1
    nsec: 500000000
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false"""


def test_offered_qos_yaml_matches_rosbag2_jazzy_layout():
    # rmw enum integers (what rclpy graph queries return) give the same text as names
    q = QosProfile(history=1, depth=10, reliability=2, durability=1, lifespan_ns=1_500_000_000)
    assert offered_qos_yaml([q]) == JAZZY_QOS
    assert offered_qos_yaml([QosProfile("keep_last", 10, "BEST_EFFORT", "transient_local",
                                        lifespan_ns={"sec": 1, "nsec": 500000000})]) == JAZZY_QOS
    assert offered_qos_yaml([]) == "[]"
    assert parse_offered_qos(JAZZY_QOS) == [q]
    assert QosProfile().deadline_ns == INFINITE_NS


def test_qos_rejects_bad_values_and_adapts_like_rosbag2():
    with pytest.raises(BagError, match="reliability 'sometimes'"):
        QosProfile(reliability="sometimes")
    with pytest.raises(BagError, match="durability 9"):
        QosProfile(durability=9)
    with pytest.raises(BagError, match="deadline -1"):
        QosProfile(deadline_ns=-1)
    rel, be, tl = QosProfile(), QosProfile(reliability="best_effort"), QosProfile(
        durability="transient_local")
    assert adapt_request_to_offers([rel, rel]) == ("reliable", "volatile")
    assert adapt_request_to_offers([rel, be]) == ("best_effort", "volatile")
    assert adapt_request_to_offers([tl, tl]) == ("reliable", "transient_local")
    assert adapt_request_to_offers([tl, rel]) == ("reliable", "volatile")


# -- layout and metadata -----------------------------------------------------------------------
def test_layout_header_channels_and_metadata_yaml(tmp_path):
    bag_dir = tmp_path / "drive1"
    bag = write_bag(bag_dir, n=50)
    summary = bag.close()
    assert sorted(os.listdir(bag_dir)) == ["drive1_0.mcap", "metadata.yaml"]
    assert summary.topic_counts == {"/seat/imu": 50, "/seat/vec": 50}

    with open(bag_dir / "drive1_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        s = reader.get_summary()
    assert header.profile == "ros2" and header.library.startswith("seatstack-bag/")
    assert {sc.name: sc.encoding for sc in s.schemas.values()} == {
        "sensor_msgs/msg/Imu": "ros2msg", "geometry_msgs/msg/Vector3Stamped": "ros2msg"}
    chans = {c.topic: c for c in s.channels.values()}
    assert {c.message_encoding for c in chans.values()} == {"cdr"}
    imu_qos = parse_offered_qos(chans["/seat/imu"].metadata["offered_qos_profiles"])
    assert imu_qos == [QosProfile(reliability="best_effort", depth=1)]
    assert chans["/seat/imu"].metadata["topic_type_hash"] == type_description_hash(
        "sensor_msgs/msg/Imu")
    assert s.statistics.message_count == 100 and len(s.chunk_indexes) >= 1
    assert any(m.name == "rosbag2" for m in s.metadata_indexes)

    raw = yaml.safe_load((bag_dir / "metadata.yaml").read_text())
    info = raw["rosbag2_bagfile_information"]
    assert list(info) == ["version", "storage_identifier", "duration", "starting_time",
                          "message_count", "topics_with_message_count", "compression_format",
                          "compression_mode", "relative_file_paths", "files", "custom_data",
                          "ros_distro"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy" and info["custom_data"] is None
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["message_count"] == 100
    assert info["starting_time"] == {"nanoseconds_since_epoch": T0}
    assert info["duration"] == {"nanoseconds": 49 * MS + 500}
    assert info["relative_file_paths"] == ["drive1_0.mcap"]
    assert info["files"] == [{"path": "drive1_0.mcap",
                              "starting_time": {"nanoseconds_since_epoch": T0},
                              "duration": {"nanoseconds": 49 * MS + 500},
                              "message_count": 100}]
    topic = info["topics_with_message_count"][0]
    assert list(topic) == ["topic_metadata", "message_count"] and topic["message_count"] == 50
    meta = topic["topic_metadata"]
    assert list(meta) == ["name", "type", "serialization_format", "offered_qos_profiles",
                          "type_description_hash"]
    assert meta["serialization_format"] == "cdr"
    assert list(meta["offered_qos_profiles"][0]) == [
        "history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
        "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
    assert meta["offered_qos_profiles"][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}


def test_metadata_text_is_laid_out_as_yaml_cpp_writes_it(tmp_path):
    bag = BagWriter(tmp_path / "b").open()
    t = bag.add_topic("/x", "geometry_msgs/msg/Vector3Stamped", type_hash="RIHS01_ab",
                      offered_qos=[QosProfile(history="keep_last", depth=5)])
    bag.write(t, serialize_message(vec(1)), T0, T0)
    bag.close()
    text = (tmp_path / "b" / "metadata.yaml").read_text()
    assert text == f"""rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 0
  starting_time:
    nanoseconds_since_epoch: {T0}
  message_count: 1
  topics_with_message_count:
    - topic_metadata:
        name: /x
        type: geometry_msgs/msg/Vector3Stamped
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 5
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_ab
      message_count: 1
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - b_0.mcap
  files:
    - path: b_0.mcap
      starting_time:
        nanoseconds_since_epoch: {T0}
      duration:
        nanoseconds: 0
      message_count: 1
  custom_data: ~
  ros_distro: jazzy"""


def test_provisional_metadata_marks_an_open_bag(tmp_path):
    bag = write_bag(tmp_path / "live", n=3)
    meta = read_metadata(tmp_path / "live")
    assert meta.custom_data == {STATE_KEY: "recording"}
    assert meta.relative_file_paths == ["live_0.mcap"]
    assert [t.name for t in meta.topics] == ["/seat/imu", "/seat/vec"]
    with pytest.raises(BagError, match="seatstack bag recover"):
        bag_info(tmp_path / "live")
    bag.close()
    assert read_metadata(tmp_path / "live").custom_data is None


# -- reading back --------------------------------------------------------------------------
@pytest.mark.parametrize("compression", [None, "zstd", "lz4"])
def test_two_independent_readers_decode_what_was_written(tmp_path, compression):
    bag_dir = tmp_path / "rt"
    bag = BagWriter(bag_dir, compression=compression, chunk_duration_s=0.05).open()
    ids = [bag.add_topic("/imu", "sensor_msgs/msg/Imu"),
           bag.add_topic("/vec", "geometry_msgs/msg/Vector3Stamped"),
           bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")]
    makers = [imu, vec, diag]
    n = 120
    for i in range(n):
        for k, (tid, make) in enumerate(zip(ids, makers)):
            bag.write(tid, serialize_message(make(i)), T0 + i * MS + k, T0 + i * MS)
    bag.close()

    def check(topic: str, i: int, msg) -> None:
        if topic == "/imu":
            assert msg.header.frame_id == f"imu{i}"
            assert msg.linear_acceleration.z == pytest.approx(9.81 + 0.001 * i, abs=0)
            assert msg.angular_velocity.x == -0.5 * i
            assert list(msg.orientation_covariance)[4] == float(i)
            assert (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) == T0 + i * MS
        elif topic == "/vec":
            assert (msg.vector.x, msg.vector.y, msg.vector.z) == (i, -i, 0.25 * i)
        else:
            st = msg.status[0]
            assert (st.level, st.name, st.values[0].key, st.values[0].value) == (
                1, f"n{i}", "k", str(i))

    seen = {"/imu": 0, "/vec": 0, "/diagnostics": 0}
    with AnyReader([bag_dir]) as reader:  # rosbags, from the directory and metadata.yaml
        assert {c.topic: c.msgtype for c in reader.connections} == {
            "/imu": "sensor_msgs/msg/Imu", "/vec": "geometry_msgs/msg/Vector3Stamped",
            "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
        for conn, stamp, raw in reader.messages():
            i = seen[conn.topic]
            check(conn.topic, i, reader.deserialize(raw, conn.msgtype))
            seen[conn.topic] += 1
    assert seen == {"/imu": n, "/vec": n, "/diagnostics": n}

    seen = dict.fromkeys(seen, 0)
    with open(bag_dir / "rt_0.mcap", "rb") as fh:  # mcap + mcap_ros2 (pure python)
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            check(channel.topic, seen[channel.topic], decoded)
            assert message.publish_time == T0 + seen[channel.topic] * MS
            seen[channel.topic] += 1
    assert seen == {"/imu": n, "/vec": n, "/diagnostics": n}

    ours = BagReader(bag_dir)
    counts = dict.fromkeys(seen, 0)
    last = 0
    for m, decoded in ours.decoded():
        assert m.log_time_ns >= last
        last = m.log_time_ns
        check(m.topic, counts[m.topic], decoded)
        counts[m.topic] += 1
    assert counts == seen


# -- splitting and chunking --------------------------------------------------------------------
def _all_files_listed_and_complete(bag_dir: Path, total: int) -> list[dict]:
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = sorted((p.name for p in bag_dir.glob("*.mcap")),
                   key=lambda s: int(s.rsplit("_", 1)[1].split(".")[0]))
    assert info["relative_file_paths"] == names
    assert [f["path"] for f in info["files"]] == names
    assert sum(f["message_count"] for f in info["files"]) == total == info["message_count"]
    for f in info["files"]:
        with open(bag_dir / f["path"], "rb") as fh:
            stats = make_reader(fh).get_summary().statistics
        assert stats.message_count == f["message_count"]
        assert stats.message_start_time == f["starting_time"]["nanoseconds_since_epoch"]
        assert stats.message_end_time - stats.message_start_time == f["duration"]["nanoseconds"]
    with AnyReader([bag_dir]) as reader:
        assert sum(1 for _ in reader.messages()) == total
    return info["files"]


def test_split_by_size_lists_every_file(tmp_path):
    limit = 40_000
    bag = write_bag(tmp_path / "sz", n=400, max_bag_size_bytes=limit, chunk_size_bytes=8192)
    bag.close()
    files = _all_files_listed_and_complete(tmp_path / "sz", 800)
    assert len(files) >= 4
    for f in files:
        data = (tmp_path / "sz" / f["path"]).read_bytes()
        # Footer = opcode, length, summary_start, summary_offset_start, crc; then the magic.
        summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
        # past the limit: at most one message, record headers and the rosbag2 metadata record
        assert 0 < summary_start <= limit + 4096, f


def test_split_by_duration_lists_every_file(tmp_path):
    bag = write_bag(tmp_path / "du", n=3500, max_bag_duration_s=1.0)  # 3.5 s of data
    bag.close()
    files = _all_files_listed_and_complete(tmp_path / "du", 7000)
    assert len(files) == 4
    starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in files]
    assert starts[0] == T0
    for k, f in enumerate(files):
        assert f["duration"]["nanoseconds"] <= 1_000_000_000
        if k:  # rosbag2's rule: split before the first message more than 1 s after the start
            assert 1_000_000_000 < starts[k] - starts[k - 1] <= 1_000_000_000 + MS


def test_split_by_duration_holds_for_log_times_out_of_order(tmp_path):
    """Messages of two topics reach the recorder slightly out of log-time order (each
    subscription is drained in turn): no file may still span more than max_bag_duration."""
    bag = BagWriter(tmp_path / "oo", max_bag_duration_s=1.0).open()
    a = bag.add_topic("/seat/imu", "sensor_msgs/msg/Imu")
    b = bag.add_topic("/seat/vec", "geometry_msgs/msg/Vector3Stamped")
    rng = np.random.default_rng(4)
    for i in range(3000):               # /seat/vec lags /seat/imu by 0-300 ms
        bag.write(a, serialize_message(imu(i)), T0 + i * MS)
        j = max(0, i - int(rng.integers(0, 300)))
        bag.write(b, serialize_message(vec(j)), T0 + j * MS)
    bag.close()
    files = _all_files_listed_and_complete(tmp_path / "oo", 6000)
    assert len(files) >= 3
    assert max(f["duration"]["nanoseconds"] for f in files) <= 1_000_000_000


def test_chunks_are_bounded_in_data_time(tmp_path):
    bag = write_bag(tmp_path / "ch", n=2000, chunk_duration_s=0.25)  # 2 s of data
    bag.close()
    with open(tmp_path / "ch" / "ch_0.mcap", "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 8
    for c in chunks:
        assert c.message_end_time - c.message_start_time < 250 * MS


def test_flush_due_writes_a_quiet_chunk_by_wall_clock(tmp_path):
    bag = BagWriter(tmp_path / "q", chunk_duration_s=0.5).open()
    t = bag.add_topic("/imu", "sensor_msgs/msg/Imu")
    bag.write(t, serialize_message(imu(0)), T0)
    wall = bag._file.chunk_wall_ns
    size = (tmp_path / "q" / "q_0.mcap").stat().st_size
    assert not bag.flush_due(wall + 400 * MS)
    assert bag.flush_due(wall + 500 * MS)
    assert (tmp_path / "q" / "q_0.mcap").stat().st_size > size
    assert not bag.flush_due(wall + 10_000 * MS)  # nothing open any more
    bag.close()


def test_finish_open_chunk_seam():
    """The one reliance on mcap's chunking: finish_open_chunk writes the open chunk and its
    message indexes to the stream right away. Fails loudly if a new mcap changes that."""
    out = io.BytesIO()
    writer = Writer(out, chunk_size=2**62, compression=CompressionType.NONE)
    writer.start(profile="ros2", library="test")
    sid = writer.register_schema("std_msgs/msg/Empty", "ros2msg", b"")
    cid = writer.register_channel("/t", "cdr", sid)
    writer.add_message(cid, log_time=5, data=b"\x00\x01\x00\x00", publish_time=4)
    before = out.getvalue()
    assert b"\x06" not in before[8 + 9:] or len(before) < 64  # no chunk written yet
    finish_open_chunk(writer)
    records = []
    try:
        for record in StreamReader(io.BytesIO(out.getvalue()), emit_chunks=True).records:
            records.append(record)
    except EndOfFile:
        pass  # no footer yet: the file is open
    kinds = [type(r) for r in records]
    assert kinds[0] is Header and Chunk in kinds and MessageIndex in kinds, kinds
    chunk = next(r for r in records if isinstance(r, Chunk))
    msgs = [r for r in breakup_chunk(chunk) if isinstance(r, Message)]
    assert [(m.log_time, m.publish_time, m.data) for m in msgs] == [(5, 4, b"\x00\x01\x00\x00")]
    size = len(out.getvalue())
    finish_open_chunk(writer)  # an empty chunk is not written
    assert len(out.getvalue()) == size


_IMU_CDR: list[bytes] = []


def _chunk_after(level: int | None) -> tuple[Chunk, bytes]:
    """One zstd chunk of 400 IMU messages finished at ``level``; and its records' bytes.

    The messages are serialized once: rclpy leaves CDR padding bytes uninitialised, so two
    serializations of one message can differ."""
    if not _IMU_CDR:
        _IMU_CDR.extend(serialize_message(imu(i)) for i in range(400))
    out = io.BytesIO()
    writer = Writer(out, chunk_size=2**62, compression=CompressionType.ZSTD)
    writer.start(profile="ros2", library="test")
    sid = writer.register_schema("sensor_msgs/msg/Imu", "ros2msg", b"")
    cid = writer.register_channel("/t", "cdr", sid)
    for i in range(400):
        writer.add_message(cid, log_time=T0 + i * MS, data=_IMU_CDR[i],
                           publish_time=T0 + i * MS)
    finish_open_chunk(writer, level)
    records = []
    try:
        for record in StreamReader(io.BytesIO(out.getvalue()), emit_chunks=True).records:
            records.append(record)
    except EndOfFile:
        pass
    chunk = next(r for r in records if isinstance(r, Chunk))
    return chunk, zstandard.ZstdDecompressor().decompress(
        chunk.data, max_output_size=chunk.uncompressed_size)


def test_zstd_level_seam():
    """The second reliance on mcap: its writer compresses a zstd chunk through the name
    ``zstandard`` in ``mcap.writer``, which now takes the level finish_open_chunk sets.

    The level must reach the compressor (level 19 is smaller than -5 on the same records),
    the records must be the same at every level, and without a level the bytes must be what
    mcap writes alone (``zstandard.compress``, level 3).
    """
    fast, raw_fast = _chunk_after(-5)
    small, raw_small = _chunk_after(19)
    default, raw_default = _chunk_after(None)
    assert raw_fast == raw_small == raw_default
    assert fast.compression == small.compression == "zstd"
    assert len(small.data) < len(default.data) < len(fast.data) < len(raw_fast)
    assert default.data == zstandard.compress(raw_default)
    import mcap.writer
    assert mcap.writer.zstandard.compress(b"x" * 1000) == zstandard.compress(b"x" * 1000)


def test_storage_presets_are_rosbag2s():
    """rosbag2_storage_mcap's README: zstd_fast = Zstd 'Fastest', zstd_small = Zstd
    'Slowest' with 4 MiB chunks; mcap C++ maps Fastest to zstd -5 and Slowest to 19."""
    assert list(STORAGE_PRESETS) == ["none", "zstd_fast", "zstd_default", "zstd_small"]
    assert (storage_preset("none").compression, storage_preset("none").zstd_level) == (None, None)
    fast, small = storage_preset("zstd_fast"), storage_preset("zstd_small")
    # ours: mcap's CompressionLevel "Default" (zstd 3)
    assert (storage_preset("zstd_default").compression,
            storage_preset("zstd_default").zstd_level) == ("zstd", 3)
    assert (fast.compression, fast.zstd_level) == ("zstd", -5)
    assert (small.compression, small.zstd_level, small.chunk_size_bytes) == (
        "zstd", 19, 4 * 1024 * 1024)
    with pytest.raises(BagError, match="storage preset 'fastwrite' is not one of none"):
        storage_preset("fastwrite")
    with pytest.raises(BagError, match="not both"):
        BagWriter("/tmp/unused", compression="lz4", storage_preset="zstd_fast")


@pytest.mark.parametrize("preset", ["none", "zstd_fast", "zstd_default", "zstd_small"])
def test_every_reader_reads_every_preset(tmp_path, preset):
    """The project's readers (BagReader, bag_info, the fast analysis reader) and the
    independent ones (rosbags, mcap's own reader) read each preset's bag message for
    message; the chunks carry the preset's compression."""
    from seat_analysis.fastbag import read_topics
    n = 3000
    bag = write_bag(tmp_path / preset, n=n, storage_preset=preset)
    bag.close()
    path = tmp_path / preset / f"{preset}_0.mcap"
    want = "" if preset == "none" else "zstd"
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {want}
    assert bag_info(tmp_path / preset).topic_counts == {"/seat/imu": n, "/seat/vec": n}
    frames = [d.header.frame_id for _, d in BagReader(tmp_path / preset).decoded(["/seat/imu"])]
    assert frames == [f"imu{i}" for i in range(n)]
    with AnyReader([tmp_path / preset]) as reader:
        conns = [c for c in reader.connections if c.topic == "/seat/imu"]
        got = [reader.deserialize(raw, c.msgtype).header.frame_id
               for c, _, raw in reader.messages(connections=conns)]
    assert got == frames
    with open(path, "rb") as fh:
        mc = [m.log_time for _, _, m in make_reader(fh).iter_messages(topics=["/seat/vec"])]
    assert mc == [T0 + i * MS + 500 for i in range(n)]
    fast = read_topics(tmp_path / preset, {"/seat/imu": "sensor_msgs/msg/Imu"})
    imu_fast = fast["/seat/imu"]
    assert imu_fast.log_ns.tolist() == [T0 + i * MS for i in range(n)]
    assert np.allclose(imu_fast.columns["az"],
                       [9.81 + 0.001 * i for i in range(n)])


def test_presets_shrink_the_bag_in_order(tmp_path):
    """Same messages: zstd_small <= zstd_default < zstd_fast < none / 2."""
    sizes = {}
    for preset in STORAGE_PRESETS:
        write_bag(tmp_path / preset, n=3000, storage_preset=preset).close()
        sizes[preset] = (tmp_path / preset / f"{preset}_0.mcap").stat().st_size
    print(sizes)
    assert sizes["zstd_small"] <= sizes["zstd_default"] < sizes["zstd_fast"] < sizes["none"] / 2


# -- crash and recovery ------------------------------------------------------------------------
def _snapshot_killed(bag: BagWriter, dest: Path) -> Path:
    """What a SIGKILL leaves: the directory as the OS has it while the writer is open."""
    shutil.copytree(bag.bag_dir, dest)
    return dest


@pytest.mark.parametrize("preset", list(STORAGE_PRESETS))
def test_killed_writer_loses_at_most_the_open_chunk_and_recovers(tmp_path, preset):
    chunk_s, n = 0.2, 1000  # 1 kHz on 2 topics for 1 s
    bag = write_bag(tmp_path / "run", n=n, chunk_duration_s=chunk_s, storage_preset=preset)
    durable = bag.durable_counts()
    killed = _snapshot_killed(bag, tmp_path / "killed")
    assert 0 < min(durable) and max(durable) < n   # some chunks out, the open one not
    bag.flush()
    assert bag.durable_counts() == [n, n]
    bag.close()
    for probe in (bag_info, BagReader):
        with pytest.raises(BagError, match="seatstack bag recover"):
            probe(killed)

    report = recover(killed)
    per_chunk = int(chunk_s * 1000)
    for topic in ("/seat/imu", "/seat/vec"):
        assert n - per_chunk <= report.topic_counts[topic] <= n
    # what the writer called durable is what survived the kill, exactly
    assert dict(zip(("/seat/imu", "/seat/vec"), durable)) == report.topic_counts
    assert report.files[0].rebuilt and report.files[0].original.name == "run_0.mcap.corrupt"
    assert (killed / "run_0.mcap.corrupt").stat().st_size > 0  # original kept
    assert report.bytes_dropped >= 0 and "recovered" in report.format()

    info = bag_info(killed)
    assert info.topic_counts == report.topic_counts
    assert read_metadata(killed).custom_data is None
    reader = BagReader(killed)
    frames = [d.header.frame_id for _, d in reader.decoded(["/seat/imu"])]
    assert frames == [f"imu{i}" for i in range(len(frames))]  # a prefix, nothing skipped
    with AnyReader([killed]) as reader:
        assert sum(1 for _ in reader.messages()) == report.message_count


@pytest.mark.parametrize("preset", ["none", "zstd_default"])
def test_recover_drops_a_chunk_cut_in_the_middle(tmp_path, preset):
    bag = write_bag(tmp_path / "cut", n=1000, chunk_duration_s=0.1, storage_preset=preset)
    bag.flush()
    killed = _snapshot_killed(bag, tmp_path / "k")
    bag.close()
    path = killed / "cut_0.mcap"
    with open(path, "rb") as fh:
        data = fh.read()
    last = _chunk_spans(data)[-1]           # cut inside the last chunk, wherever it is
    with open(path, "wb") as fh:
        fh.write(data[: (last[0] + last[1]) // 2])
    report = recover(killed)
    f = report.files[0]
    assert f.rebuilt and f.bytes_dropped > 0 and "truncated" in f.reason
    assert 0 < f.message_count < 2000
    assert bag_info(killed).message_count == f.message_count
    assert recover(killed).files[0].rebuilt is False  # now complete: left alone


def _chunk_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte offsets of every Chunk record of an MCAP file (opcode 0x06)."""
    spans, pos = [], 8
    while pos + 9 <= len(data):
        op, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if op == 0x06:
            spans.append((pos, pos + 9 + length))
        if op == 0x0F:          # DataEnd: the summary follows
            break
        pos += 9 + length
    return spans


def test_recover_complete_bag_is_untouched(tmp_path):
    write_bag(tmp_path / "ok", n=10).close()
    before = (tmp_path / "ok" / "ok_0.mcap").read_bytes()
    report = recover(tmp_path / "ok")
    assert not report.files[0].rebuilt and report.message_count == 20
    assert (tmp_path / "ok" / "ok_0.mcap").read_bytes() == before


# -- bad inputs --------------------------------------------------------------------------------
def test_writer_refuses_a_non_empty_dir_and_unwritable_places(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old.mcap").write_bytes(b"precious")
    with pytest.raises(BagError, match="not empty"):
        BagWriter(tmp_path / "full").open()
    assert (tmp_path / "full" / "old.mcap").read_bytes() == b"precious"
    (tmp_path / "afile").write_text("x")
    with pytest.raises(BagError, match="afile"):
        BagWriter(tmp_path / "afile" / "bag").open()
    with pytest.raises(BagError, match="not a directory"):
        BagWriter(tmp_path / "afile").open()
    BagWriter(tmp_path / "empty_ok").open().close()  # an empty existing dir is fine


def test_writer_argument_and_lifecycle_errors(tmp_path):
    with pytest.raises(BagError, match="minimum split size"):
        BagWriter(tmp_path / "a", max_bag_size_bytes=100)
    with pytest.raises(BagError, match="chunk_duration_s"):
        BagWriter(tmp_path / "a", chunk_duration_s=0)
    with pytest.raises(BagError, match="compression 'gzip'"):
        BagWriter(tmp_path / "a", compression="gzip")
    bag = BagWriter(tmp_path / "b")
    with pytest.raises(BagError, match="not open"):
        bag.add_topic("/x", "sensor_msgs/msg/Imu")
    bag.open()
    with pytest.raises(BagError, match="absolute"):
        bag.add_topic("x", "sensor_msgs/msg/Imu")
    with pytest.raises(BagError, match="no_msgs/msg/Nope"):
        bag.add_topic("/x", "no_msgs/msg/Nope")
    bag.add_topic("/x", "sensor_msgs/msg/Imu")
    with pytest.raises(BagError, match="already recorded as sensor_msgs/msg/Imu"):
        bag.add_topic("/x", "geometry_msgs/msg/Vector3Stamped")
    with pytest.raises(BagError, match="'/y' was not added"):
        bag.write("/y", b"", T0)
    with pytest.raises(BagError, match="topic id 7"):
        bag.write(7, b"", T0)
    bag.close()
    with pytest.raises(BagError, match="not open"):
        bag.write("/x", serialize_message(imu(0)), T0)


def test_bad_bag_dirs_give_clear_errors(tmp_path):
    for probe in (bag_info, BagReader, recover):
        with pytest.raises(BagError, match="does not exist"):
            probe(tmp_path / "missing")
    (tmp_path / "nomcap").mkdir()
    (tmp_path / "nomcap" / "notes.txt").write_text("x")
    for probe in (bag_info, BagReader, recover):
        with pytest.raises(BagError, match="holds no .mcap"):
            probe(tmp_path / "nomcap")
    empty = BagWriter(tmp_path / "empty").open()
    empty.add_topic("/x", "sensor_msgs/msg/Imu")
    empty.close()
    for probe in (bag_info, BagReader):
        with pytest.raises(BagError, match="holds no messages"):
            probe(tmp_path / "empty")
    assert read_metadata(tmp_path / "empty").starting_time_ns == 2**63 - 1  # as rosbag2


def test_truncated_file_points_to_recover(tmp_path):
    write_bag(tmp_path / "tr", n=50).close()
    path = tmp_path / "tr" / "tr_0.mcap"
    os.truncate(path, path.stat().st_size - 10)
    for probe in (bag_info, BagReader):
        with pytest.raises(BagError, match=r"truncated.*seatstack bag recover"):
            probe(tmp_path / "tr")


def test_cli_bag_info_and_recover(tmp_path, capsys):
    write_bag(tmp_path / "c", n=20).close()
    assert cli_main(["bag", "info", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "Storage id:        mcap" in out and "Messages:          40" in out
    assert "Topic: /seat/imu" in out and "Count: 20" in out and "Serialization Format: cdr" in out
    assert out.strip() == format_info(bag_info(tmp_path / "c")).strip()
    assert cli_main(["bag", "recover", str(tmp_path / "c")]) == 0
    assert cli_main(["bag", "info", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ERROR: ") and "nope" in err
