"""Read the messages of a bag directory in log-time order, as CDR bytes or decoded.

Decoding uses ``mcap_ros2``'s pure-Python CDR decoder, driven by the ``ros2msg`` schema stored
in the file, so neither rclpy nor the message packages are needed to analyse a bag.
"""
from __future__ import annotations

import heapq
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap_ros2.decoder import DecoderFactory

from ..errors import BagError
from ._files import bag_files, read_summary, recorder_was_killed, recover_hint

__all__ = ["BagMessage", "BagReader", "read_messages"]


class BagMessage(NamedTuple):
    """One recorded message.

    Attributes
    ----------
    topic : str
    type_name : str
        ``pkg/msg/Type``.
    log_time_ns : int
        Receive time, integer nanoseconds since the Unix epoch.
    publish_time_ns : int
        Send time (publisher's source timestamp), integer ns.
    data : bytes
        The CDR-serialized message.
    """

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


class BagReader:
    """The messages of a bag directory, merged across its split files in log-time order.

    Parameters
    ----------
    bag_dir : str or Path

    Raises
    ------
    BagError
        As :func:`seat_common.bag.info.bag_info`: missing directory, no ``.mcap``, a truncated
        or corrupt file (run ``seatstack bag recover DIR``), a bag never closed, or no message.
    """

    def __init__(self, bag_dir: str | os.PathLike[str]) -> None:
        self.bag_dir = Path(bag_dir)
        self.files = bag_files(self.bag_dir)
        if recorder_was_killed(self.bag_dir) is not None:
            raise BagError(f"bag {self.bag_dir} was not closed: its recorder is still running "
                           f"or was killed; once it is not running, {recover_hint(self.bag_dir)}"
                           ) from None
        self._summaries = [read_summary(f, self.bag_dir) for f in self.files]
        self.topics: dict[str, str] = {}
        total = 0
        for summary in self._summaries:
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                self.topics.setdefault(channel.topic, schema.name if schema else "")
            total += summary.statistics.message_count  # type: ignore[union-attr]
        if total == 0:
            raise BagError(f"bag {self.bag_dir} holds no messages; record something first"
                           ) from None
        self.message_count = total
        self._schemas: dict[str, Any] = {}
        self._decoders: dict[str, Any] = {}

    def _iter_file(self, index: int, topics: list[str] | None) -> Iterator[BagMessage]:
        path = self.files[index]
        try:
            with open(path, "rb") as fh:
                reader = SeekingReader(fh, validate_crcs=True)  # a flipped byte is an error
                for schema, channel, message in reader.iter_messages(
                        topics=topics, log_time_order=True):
                    name = schema.name if schema is not None else ""
                    if schema is not None and name not in self._schemas:
                        self._schemas[name] = (channel.message_encoding, schema)
                    yield BagMessage(channel.topic, name, message.log_time,
                                     message.publish_time, message.data)
        except (McapError, ValueError) as exc:
            raise BagError(f"{path} cannot be read ({exc}); {recover_hint(self.bag_dir)}"
                           ) from None

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield :class:`BagMessage` in log-time order (ties: file order).

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics; an unknown topic is a :class:`BagError`.
        """
        wanted = None if topics is None else list(topics)
        if wanted is not None:
            missing = sorted(set(wanted) - set(self.topics))
            if missing:
                raise BagError(f"bag {self.bag_dir} has no topic {', '.join(missing)}; it has "
                               f"{', '.join(sorted(self.topics))}") from None
        streams = [self._iter_file(i, wanted) for i in range(len(self.files))]
        if len(streams) == 1:
            yield from streams[0]
            return
        yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)

    __iter__ = messages

    def decode(self, message: BagMessage) -> Any:
        """Decode ``message.data`` with the schema stored in the bag (``mcap_ros2``).

        Returns an object with the message's fields as attributes (nested messages too).
        """
        decoder = self._decoders.get(message.type_name)
        if decoder is None:
            entry = self._schemas.get(message.type_name)
            if entry is None:
                raise BagError(f"no schema for {message.type_name!r} in bag {self.bag_dir}; "
                               "decode only messages this reader yielded") from None
            encoding, schema = entry
            # One factory per type: DecoderFactory caches by schema id, and ids may be
            # reused for other types in other files.
            decoder = DecoderFactory().decoder_for(encoding, schema)
            if decoder is None:
                raise BagError(f"messages of {message.type_name} are {encoding!r} with a "
                               f"{schema.encoding!r} schema; only cdr + ros2msg can be "
                               "decoded") from None
            self._decoders[message.type_name] = decoder
        return decoder(message.data)

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """Yield ``(message, decoded)`` pairs in log-time order."""
        for message in self.messages(topics):
            yield message, self.decode(message)


def read_messages(bag_dir: str | os.PathLike[str],
                  topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Shortcut for ``BagReader(bag_dir).messages(topics)``."""
    return BagReader(bag_dir).messages(topics)
