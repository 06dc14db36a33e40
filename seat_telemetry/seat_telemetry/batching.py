"""The recorder's batching, without ROS: from the middleware's queues into the bag.

:class:`BagPump` is the recorder's bag thread. Every ``period_s`` (20 ms) it takes every
pending message of every topic through a ``take_batch`` function (the node passes its
rclpy seam, ``take_raw_batch``; anything with the same signature works), writes each
topic's batch to the bag in one :meth:`seat_common.bag.BagWriter.write_many`, counts what
was written and what the publishers' sequence numbers say was lost, and lets the writer
fsync each chunk. The file rotation (split by size or by duration of data) is the
:class:`~seat_common.bag.BagWriter`'s own. At the end of a drive, :meth:`BagPump.finish`
takes what is still queued, all of it, and closes the bag.

:func:`recorder_report` is the recorder's /diagnostics status, :func:`wait_until_quiet`
its end-of-drive drain. Which topics it records is :mod:`seat_telemetry.discovery`.
"""
from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from seat_common.bag import BagWriter
from seat_common.bag.qos import QosProfile
from seat_common.errors import BagError

__all__ = ["BagPump", "RecorderStats", "RecorderReport", "TopicRegistration", "TakeBatch",
           "TAKE_PERIOD_S", "DRAIN_LIMIT", "count_sequence_gaps", "recorder_report",
           "wait_until_quiet"]

#: Period of the bag thread [s]: it takes every pending message of every topic, then
#: sleeps. 20 ms is ~20 messages per 1 kHz topic per batch; the DDS queues hold 10 s.
TAKE_PERIOD_S = 0.02
#: Most messages one batch takes from one topic before moving on.
DRAIN_LIMIT = 20000

#: ``take_batch(source, limit, datas, recv_ns, src_ns, seqs) -> n``: take up to ``limit``
#: pending messages of ``source``, appending each one's CDR bytes, receive and source
#: timestamps [ns] (0: unknown) and publication sequence number (0: unknown) to the lists;
#: return how many were taken.
TakeBatch = Callable[[Any, int, list, list, list, list], int]


@dataclass(frozen=True)
class TopicRegistration:
    """A topic to add to the bag before any of its messages is taken."""

    index: int
    name: str
    type_name: str
    offers: tuple[QosProfile, ...]
    type_hash: str
    source: Any = None


@dataclass
class RecorderStats:
    """What the recorder wrote and lost, per topic in the order topics were added."""

    #: messages written per topic
    written: list[int] = field(default_factory=list)
    #: messages already synced to disk per topic (see BagWriter.durable_counts)
    on_disk: list[int] = field(default_factory=list)
    #: messages lost per topic: sequence numbers its single publisher skipped
    gaps: list[int] = field(default_factory=list)
    #: CDR bytes written [bytes]
    payload_bytes: int = 0
    write_errors: int = 0
    #: why writing stopped ('' while it goes on)
    error: str = ""


def count_sequence_gaps(last_seq: int, seqs: Sequence[int]) -> tuple[int, int]:
    """Messages missing between publication sequence numbers: ``(missing, new last)``.

    ``last_seq`` is the last number seen before ``seqs`` (0: none). A number 0 (unknown) is
    skipped; a number not above the last (a restarted publisher, whose numbers start again)
    counts none and becomes the last.
    """
    if seqs and seqs[0] == last_seq + 1 and seqs[-1] - seqs[0] == len(seqs) - 1:
        return 0, seqs[-1]                    # the usual batch: consecutive
    gaps = 0
    for seq in seqs:
        if seq:
            if last_seq and seq > last_seq + 1:
                gaps += seq - last_seq - 1
            last_seq = seq
    return gaps, last_seq


class BagPump(threading.Thread):
    """The recorder's bag thread: takes every pending message of every topic, writes it.

    It owns ``bag`` (open, no topic added yet) from :meth:`start` on and closes it when it
    ends. Topics come through :meth:`add_topic` from another thread; each is added to the
    bag before any of its messages is taken.

    Parameters
    ----------
    bag : BagWriter
    take_batch : TakeBatch
        Takes the pending messages of one topic's ``source``.
    period_s : float
        Time from the start of one round over the topics to the next [s].
    drain_limit : int
        Most messages taken from one topic per round.
    clock_ns : callable
        The receive time [ns] of a message whose ``recv_ns`` is 0 (the middleware gave
        none); the system clock, as rosbag2 stamps it.
    """

    def __init__(self, bag: BagWriter, take_batch: TakeBatch, *,
                 period_s: float = TAKE_PERIOD_S, drain_limit: int = DRAIN_LIMIT,
                 clock_ns: Callable[[], int] = time.time_ns) -> None:
        super().__init__(name="recorder-bag-writer", daemon=True)
        self.bag = bag
        self.take_batch = take_batch
        self.period_s = period_s
        self.drain_limit = drain_limit
        self.clock_ns = clock_ns
        self.stats = RecorderStats()
        #: per topic, whether it has exactly one publisher (only then do gaps count)
        self.single_publisher: list[bool] = []
        self.registrations: collections.deque[TopicRegistration] = collections.deque()
        self.stop_when_empty = threading.Event()
        self.failed = threading.Event()
        self.received = 0                 # messages taken (read by other threads)
        self._sources: list[Any] = []
        self._last_seq: list[int] = []

    # -- other threads --------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offers: tuple[QosProfile, ...],
                  type_hash: str, source: Any) -> int:
        """Queue a topic for the bag (``type_hash`` other than ``RIHS01_...`` is dropped);
        returns its index, the bag's topic id."""
        index = len(self.single_publisher)
        self.single_publisher.append(len(offers) == 1)
        self.registrations.append(TopicRegistration(
            index, name, type_name, tuple(offers),
            type_hash if type_hash.startswith("RIHS01_") else "", source))
        return index

    def finish(self) -> None:
        """Take everything still pending (however many rounds), close the bag, end (the
        thread must have been started)."""
        self.stop_when_empty.set()
        self.join()

    # -- the thread -----------------------------------------------------------------------
    def run(self) -> None:
        bag = self.bag
        try:
            while True:
                last_round = self.stop_when_empty.is_set()
                t0 = time.monotonic()
                self._register()
                self._take_all()
                if last_round:                 # what was pending when asked to stop: all of
                    while self._take_all():    # it (a round is drain_limit per topic)
                        pass
                    break
                if bag.flush_due():
                    self.stats.on_disk = bag.durable_counts()
                self.stop_when_empty.wait(max(0.0, self.period_s - (time.monotonic() - t0)))
        except (OSError, BagError) as exc:
            self.stats.write_errors += 1
            self.stats.error = str(exc)
            self.failed.set()
        except Exception as exc:  # noqa: BLE001  (a take error): stop, say why
            self.stats.error = f"{type(exc).__name__}: {exc}"
            self.failed.set()
        finally:
            try:
                bag.close()
                self.stats.on_disk = bag.durable_counts()   # closed: all of it
            except (OSError, BagError) as exc:
                self.stats.error = self.stats.error or str(exc)
                self.failed.set()

    def _register(self) -> None:
        while self.registrations:
            item = self.registrations.popleft()
            topic_id = self.bag.add_topic(item.name, item.type_name, offered_qos=item.offers,
                                          type_hash=item.type_hash or None)
            assert topic_id == item.index
            self.stats.written.append(0)
            self.stats.gaps.append(0)
            self._last_seq.append(0)
            self._sources.append(item.source)

    def _take_all(self) -> int:
        """One batch per topic: take, write, count. Returns the messages taken."""
        stats, bag = self.stats, self.bag
        total = 0
        for index, source in enumerate(self._sources):
            datas: list[bytes] = []
            recv: list[int] = []
            src: list[int] = []
            seqs: list[int] = []
            n = self.take_batch(source, self.drain_limit, datas, recv, src, seqs)
            if not n:
                continue
            if 0 in recv:                     # the middleware gave no receive time
                now = self.clock_ns()
                recv = [r or now for r in recv]
            bag.write_many(index, datas, recv, src, seqs)
            total += n
            stats.written[index] += n
            stats.payload_bytes += sum(map(len, datas))
            gaps, self._last_seq[index] = count_sequence_gaps(self._last_seq[index], seqs)
            if gaps and self.single_publisher[index]:
                stats.gaps[index] += gaps
        if total:
            stats.on_disk = bag.durable_counts()
        self.received += total
        return total


@dataclass(frozen=True)
class RecorderReport:
    """The recorder's /diagnostics status: ``level`` is "OK", "WARN" or "ERROR"."""

    level: str
    message: str
    values: dict


def recorder_report(stats: RecorderStats, names: Sequence[str], *, topics_pending: int,
                    files: int) -> RecorderReport:
    """The status from the counters: ERROR once writing failed, WARN once a message was
    lost (a sequence gap or a failed write), else OK; the totals and, per topic in
    ``names`` (the topics added, in order), messages written, on disk and lost."""
    written, on_disk, gaps = list(stats.written), list(stats.on_disk), list(stats.gaps)
    drops = sum(gaps) + stats.write_errors
    if stats.error:
        level, message = "ERROR", f"write failed: {stats.error}"
    elif drops:
        level, message = "WARN", f"{drops} messages dropped"
    else:
        level, message = "OK", f"recording {len(written)} topics"
    values: dict[str, object] = {
        "messages_written": sum(written), "bytes_written": stats.payload_bytes,
        "drops": drops, "topics_pending": topics_pending, "files": files}
    for index, name in enumerate(list(names)[:len(written)]):
        values[f"{name} messages"] = written[index]
        values[f"{name} on disk"] = on_disk[index] if index < len(on_disk) else 0
        values[f"{name} drops"] = gaps[index]
    return RecorderReport(level, message, values)


def wait_until_quiet(received: Callable[[], int], failed: Callable[[], bool], *,
                     quiet_s: float = 0.2, limit_s: float = 3.0, poll_s: float = 0.02,
                     clock: Callable[[], float] = time.monotonic,
                     sleep: Callable[[float], Any] = time.sleep) -> bool:
    """Wait until ``received()`` has not changed for ``quiet_s`` [s], at most ``limit_s``
    [s] or until ``failed()``: then nothing already delivered to the readers is left when
    the bag closes. Returns whether it went quiet."""
    deadline = clock() + limit_s
    last, quiet_since = received(), clock()
    while clock() < deadline and not failed():
        sleep(poll_s)
        now, n = clock(), received()
        if n != last:
            last, quiet_since = n, now
        elif now - quiet_since >= quiet_s:
            return True
    return False
