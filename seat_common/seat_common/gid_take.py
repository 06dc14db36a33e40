"""Take a sample with its publisher's GID: the one rclpy/ctypes seam of the command pin.

rclpy 7.1.6's ``take_message`` returns a message info of timestamps and sequence numbers
only; rmw's ``rmw_message_info_t`` also holds ``publisher_gid``. :class:`GidSubscription`
calls ``rcl_take_serialized_message`` of the process's own librcl (the one rclpy loaded)
through ctypes on the subscription's ``rcl_subscription_t *`` (``handle.pointer``), under
the handle's lock, into one reused rcutils byte array. Layout (rmw, Jazzy):
``rmw_message_info_t`` = source and received timestamp (int64 [ns]), publication and
reception sequence number (uint64), ``rmw_gid_t`` (implementation identifier pointer +
``uint8 data[16]``), ``bool from_intra_process``. The first sample checks it: its
identifier must be this process's rmw implementation and its GID one the graph lists
(:meth:`GidSubscription.check_layout`); ``tests/test_publisher_pin_ros.py`` checks it too.
:func:`command_publishers` is the graph's side: ``(gid, node)`` of each publisher.
"""
from __future__ import annotations

import ctypes

from rclpy.node import Node
from rclpy.qos import QoSProfile

from seat_common.polling import hide_from_executor
from seat_common.publisher_pin import GID_BYTES, READER_DEPTH

__all__ = ["GidSubscription", "command_publishers", "watch_publishers"]

_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _ByteArray(ctypes.Structure):          # rcutils_uint8_array_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_char)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):                # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_void_p),
                ("data", ctypes.c_uint8 * GID_BYTES)]


class _MessageInfo(ctypes.Structure):        # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64), ("publisher_gid", _Gid),
                ("from_intra_process", ctypes.c_bool),
                ("_spare", ctypes.c_uint8 * 64)]   # room if a newer rmw appends a field


def _loaded_library(name: str) -> ctypes.CDLL:
    """The library ``name`` as this process already loaded it (rclpy's own copy)."""
    with open("/proc/self/maps", encoding="utf-8") as f:
        for line in f:
            path = line.rstrip().rsplit(" ", 1)[-1]
            if path.rsplit("/", 1)[-1] == name:
                return ctypes.CDLL(path)
    raise RuntimeError(f"{name} is not loaded in this process (is rclpy initialised?)")


#: where the GID's bytes are in the message info [bytes from its start]
_GID_OFFSET = _MessageInfo.publisher_gid.offset + _Gid.data.offset
_LIBS: dict = {}


def _libs():
    if not _LIBS:
        rcl, rcu = _loaded_library("librcl.so"), _loaded_library("librcutils.so")
        rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p,
                                                    ctypes.POINTER(_ByteArray),
                                                    ctypes.POINTER(_MessageInfo),
                                                    ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcu.rcutils_get_default_allocator.restype = _Allocator
        rcu.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_ByteArray), ctypes.c_size_t,
                                                 ctypes.POINTER(_Allocator)]
        rcu.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_ByteArray)]
        _LIBS.update(rcl=rcl, rcu=rcu)
    return _LIBS["rcl"], _LIBS["rcu"]


def command_publishers(node: Node, topic: str) -> list[tuple[bytes, str]]:
    """``[(endpoint GID, "namespace/node")]`` of the publishers on ``topic``."""
    return [(bytes(i.endpoint_gid), f"{i.node_namespace.rstrip('/')}/{i.node_name}")
            for i in node.get_publishers_info_by_topic(node.resolve_topic_name(topic))]


def watch_publishers(node: Node, pin, topic: str) -> str:
    """Show the pin (:class:`seat_common.publisher_pin.PublisherPin`) the graph's publishers
    on ``topic``, log a (re)pin; returns :meth:`PublisherPin.observe`'s event."""
    event = pin.observe(command_publishers(node, topic))
    if event == "pinned":
        node.get_logger().info(f"command publisher pinned: {pin.node} ({pin.gid.hex()})")
    elif event == "repinned":
        node.get_logger().warning(f"command publisher re-pinned (the pinned one left the "
                                  f"graph): {pin.node} ({pin.gid.hex()})")
    elif event == "gone":
        node.get_logger().info(f"no foreign publisher on {topic} left")
    return event


class GidSubscription:
    """Non-blocking ``take()`` of one topic's CDR bytes with the publisher's GID, from the
    thread that owns it (hidden from executors, as :class:`seat_common.polling
    .PolledSubscription`, and usable with its ``SubscriptionWaiter``). The reader keeps at
    least ``min_depth`` samples (:data:`seat_common.publisher_pin.READER_DEPTH`)."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile,
                 capacity: int = 256, min_depth: int = READER_DEPTH) -> None:
        from rclpy.utilities import get_rmw_implementation_identifier
        self._rcl, rcu = _libs()
        self._rcu = rcu
        qos.depth = max(qos.depth, min_depth)
        self.sub = node.create_subscription(msg_type, topic, lambda *_a: None, qos, raw=True)
        hide_from_executor(node, self.sub)
        self._rmw = get_rmw_implementation_identifier().encode()
        self._ident = 0                      # the identifier pointer, once checked
        self._arr = _ByteArray()
        self._info = _MessageInfo()
        alloc = rcu.rcutils_get_default_allocator()
        if rcu.rcutils_uint8_array_init(ctypes.byref(self._arr), capacity,
                                        ctypes.byref(alloc)) != 0:
            raise MemoryError("rcutils_uint8_array_init failed")
        self._take = self._rcl.rcl_take_serialized_message
        self._args = (ctypes.byref(self._arr), ctypes.byref(self._info), None)
        self._gid_addr = ctypes.addressof(self._info) + _GID_OFFSET

    def take(self) -> tuple[bytes, int, bytes] | None:
        """``(CDR bytes, received_timestamp [ns, system clock], publisher GID)`` of the
        oldest pending sample, or None.

        Raises
        ------
        RuntimeError
            If rcl fails, or the message info does not have the layout this module reads.
        """
        h = self.sub.handle
        with h:
            ret = self._take(h.pointer, *self._args)
        if ret != _RCL_RET_OK:
            if ret == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
                return None
            raise RuntimeError(f"rcl_take_serialized_message on {self.sub.topic_name} "
                               f"failed: {ret}")
        info = self._info
        ident = info.publisher_gid.implementation_identifier
        if ident != self._ident:
            self._check_identifier(ident)
        a = self._arr
        return (ctypes.string_at(a.buffer, a.buffer_length), info.received_timestamp,
                ctypes.string_at(self._gid_addr, GID_BYTES))

    def _check_identifier(self, ptr: int) -> None:
        got = ctypes.string_at(ptr) if ptr else b""
        if got != self._rmw:
            raise RuntimeError(f"rmw_message_info_t layout not as expected: publisher GID "
                               f"of {got!r}, not {self._rmw!r}; update seat_common.gid_take")
        self._ident = ptr

    def check_layout(self, graph_gids) -> bool:
        """True if the GID of the last sample taken is one of ``graph_gids`` (the graph's
        endpoint GIDs of this topic): the layout read here is the rmw's."""
        return ctypes.string_at(self._gid_addr, GID_BYTES) in set(graph_gids)

    def destroy(self) -> None:
        if self._arr.buffer_capacity:
            self._rcu.rcutils_uint8_array_fini(ctypes.byref(self._arr))
        self.sub.destroy()
