"""Real-hardware side of the seat stack (no rclpy in this package).

* :mod:`.protocol` -- the binary frame protocol between the host (the ROS driver) and the
  seat's embedded actuator controller: layouts, pack/unpack, stream decoder, sequence numbers;
* :mod:`.transport` -- UDP (localhost by default) and serial / pty links carrying the frames,
  plus a fault injector for tests and bench demos;
* :mod:`.emulator` -- ``python -m seat_hardware.emulator``: a stand-in embedded controller
  that speaks the protocol and steps the plant at 1 kHz, with its own hardware watchdog.

The ROS adapter is :mod:`seat_hardware.nodes.driver_node`; the guide is ``docs/hardware.md``.
"""
from __future__ import annotations

__all__ = ["protocol", "transport", "emulator"]
