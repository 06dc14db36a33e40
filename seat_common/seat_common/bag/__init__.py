"""rosbag2-compatible MCAP bags: write, read, inspect and recover, from serialized CDR bytes.

No rclpy in this subpackage: messages come in and go out as CDR bytes (what
``rclpy.serialization`` and ``raw=True`` subscriptions give), so it runs anywhere, and the
bags it writes open with ``ros2 bag``, ``rosbags`` and Foxglove. See ``docs/recording.md``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from seat_common.lazy import lazy_exports

if TYPE_CHECKING:
    from .info import BagInfo, FileInfo, TopicInfo, bag_info, format_info
    from .metadata import BagMetadata, read_metadata
    from .msgdefs import message_definition, type_description_hash
    from .qos import QosProfile, offered_qos_yaml
    from .reader import BagMessage, BagReader, read_messages
    from .recover import FileRecovery, RecoveryReport, recover
    from .writer import BagSummary, BagWriter

#: public name -> its submodule, imported on first use (PEP 562): a light submodule
#: (msgdefs, qos, metadata) does not load the mcap reader and writer
_LAZY = {
    **dict.fromkeys(("BagInfo", "FileInfo", "TopicInfo", "bag_info", "format_info"), "info"),
    **dict.fromkeys(("BagMetadata", "read_metadata"), "metadata"),
    **dict.fromkeys(("message_definition", "type_description_hash"), "msgdefs"),
    **dict.fromkeys(("QosProfile", "offered_qos_yaml"), "qos"),
    **dict.fromkeys(("BagMessage", "BagReader", "read_messages"), "reader"),
    **dict.fromkeys(("FileRecovery", "RecoveryReport", "recover"), "recover"),
    **dict.fromkeys(("BagSummary", "BagWriter"), "writer"),
}

__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY)

__all__ = [
    "BagWriter", "BagSummary",
    "BagReader", "BagMessage", "read_messages",
    "bag_info", "format_info", "BagInfo", "FileInfo", "TopicInfo",
    "recover", "RecoveryReport", "FileRecovery",
    "QosProfile", "offered_qos_yaml",
    "message_definition", "type_description_hash",
    "BagMetadata", "read_metadata",
]
