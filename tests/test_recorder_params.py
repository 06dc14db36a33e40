"""The recorder's parameter specification, shared by the node and the launcher (no rclpy, no
process: the node side is tests/test_recorder_ros.py::
test_node_and_launcher_accept_the_same_recorder_parameters)."""
from __future__ import annotations

import pytest

from seat_common.bag.writer import MIN_SPLIT_SIZE_BYTES
from seat_common.paramspec import ParamSpecError, validate_value
from seat_telemetry.errors import TelemetryError
from seatstack.launch.graph import NODES, node_specs
from seat_telemetry.nodes.recorder_params import (ALL_TOPICS, RECORDER_PARAMS, TopicRequest,
                                             check_params, parse_topics)


def test_the_launcher_validates_with_the_specs_the_node_declares():
    recorder = next(n for n in NODES if n.name == "recorder")
    assert node_specs(recorder) is RECORDER_PARAMS
    from seat_common.paramspec import RT_PARAMS
    assert [s.name for s in RECORDER_PARAMS] == ["bag_dir", "topics", "max_bag_size",
                                                 "max_bag_duration", "chunk_duration",
                                                 "storage_preset_profile"] + [
        s.name for s in RT_PARAMS]
    for spec in RECORDER_PARAMS:                      # every default passes its own spec
        validate_value(spec, spec.default, "recorder")
    assert check_params({s.name: s.default for s in RECORDER_PARAMS}) == []


def test_storage_preset_defaults_to_zstd_default_and_refuses_others_in_one_line():
    spec = next(s for s in RECORDER_PARAMS if s.name == "storage_preset_profile")
    assert spec.default == "zstd_default"
    assert spec.choices == ("none", "zstd_fast", "zstd_default", "zstd_small")
    for name in spec.choices:
        assert validate_value(spec, name, "recorder") == name
    with pytest.raises(ParamSpecError) as info:
        validate_value(spec, "fastwrite", "recorder")
    assert "\n" not in str(info.value)
    assert str(info.value).startswith("recorder: parameter storage_preset_profile")


@pytest.mark.parametrize("size", [0, MIN_SPLIT_SIZE_BYTES, 10**9])
def test_max_bag_size_zero_or_at_least_the_minimum_split(size):
    assert check_params({"max_bag_size": size, "topics": ["/a"]}) == [TopicRequest("/a")]


@pytest.mark.parametrize("size", [1, MIN_SPLIT_SIZE_BYTES - 1])
def test_max_bag_size_below_the_minimum_split_is_one_line_naming_it(size):
    with pytest.raises(ParamSpecError) as info:
        check_params({"max_bag_size": size})
    assert str(info.value) == (
        f"recorder: parameter max_bag_size must be 0 (never split) or at least 1024 bytes "
        f"(rosbag2's minimum split size), got {size}")


@pytest.mark.parametrize("topics", [[], [ALL_TOPICS], (ALL_TOPICS,)])
def test_every_topic(topics):
    assert check_params({"topics": topics}) == []


def test_topics_entries():
    assert parse_topics(["/a", " /b : sensor_msgs/Imu "]) == [
        TopicRequest("/a"), TopicRequest("/b", "sensor_msgs/msg/Imu")]
    cases = {("seat/imu",): "recorder: topics entry 'seat/imu': the topic must be an absolute "
                            "name like '/seat/imu' (optionally ':pkg/msg/Type')",
             ("/a", "/a"): "recorder: topics entry '/a': /a is listed twice",
             ("/a", "*"): "recorder: topics entry '*': '*' (every topic) must be the only entry"}
    for topics, message in cases.items():
        with pytest.raises(ParamSpecError) as info:
            check_params({"topics": list(topics)})
        assert str(info.value) == message
    with pytest.raises(TelemetryError, match="listed twice"):
        parse_topics(["/a", "/a"])
