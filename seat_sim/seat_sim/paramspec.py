"""The plant's ROS parameters: Table 1 as :class:`~seat_common.paramspec.ParamSpec` values
(no rclpy). Declared by the simulator, the hardware driver's emulator and the controller,
which designs its gain on them."""
from __future__ import annotations

from seat_common.paramspec import ParamSpec

from .params import PARAM_DOC, PARAM_UNITS, TABLE1

__all__ = ["PLANT_PARAMS"]

#: Plant parameters of Table 1, named as in the paper, SI units (kg, N/m, N s/m).
PLANT_PARAMS = tuple(
    ParamSpec(name, float(getattr(TABLE1, name)), PARAM_DOC[name], PARAM_UNITS[name],
              lo=0.0, lo_open=name not in ("c1", "c2"))
    for name in PARAM_UNITS
)
