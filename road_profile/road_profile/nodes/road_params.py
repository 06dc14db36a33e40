"""The road node's ROS parameters (no rclpy, no numba): the launcher validates params files
with them without loading the node."""
from __future__ import annotations

from road_profile.iso8608 import N_HARMONICS, N_MAX_CYCLES_M, N_MIN_CYCLES_M
from seat_common.paramspec import RT_PARAMS, ParamSpec

__all__ = ["ROAD_PARAMS"]

ROAD_PARAMS = (
    ParamSpec("road_class", "B", "ISO 8608 class: paper's A-D or ISO-A..ISO-H"),
    ParamSpec("seed", 0, "seed of the random phases", "", lo=0),
    ParamSpec("speed_kmh", 100.0, "bus speed", "km/h", lo=0.0, lo_open=True, hi=300.0),
    ParamSpec("road_csv", "", "CSV of measured (distance m, elevation m); empty = synthetic"),
    ParamSpec("n_harmonics", N_HARMONICS, "harmonics of eq. (24)", "", lo=1,
              hi=100000),
    ParamSpec("n_min_cycles_m", N_MIN_CYCLES_M, "lowest spatial frequency",
              "cycles/m", lo=0.0, lo_open=True),
    ParamSpec("n_max_cycles_m", N_MAX_CYCLES_M, "highest spatial frequency",
              "cycles/m", lo=0.0, lo_open=True),
    ParamSpec("rate_hz", 1000.0, "sample rate of the road (= the plant's rate)", "Hz",
              lo=10.0, hi=10000.0),
    ParamSpec("duration_s", 0.0, "samples to publish, as drive time (0 = distance or forever)",
              "s", lo=0.0),
    ParamSpec("distance_m", 0.0, "samples to publish, as distance (0 = duration or forever)",
              "m", lo=0.0),
    ParamSpec("chunk_s", 0.01, "duration of one published chunk", "s", lo=0.001, hi=10.0),
    ParamSpec("lead_s", 1.0, "how far ahead of real time the road is published", "s", lo=0.0,
              hi=30.0),
) + RT_PARAMS
