"""Any CiA 402 servo drive behind the simulator's topics (no rclpy in the core modules)."""
from __future__ import annotations
