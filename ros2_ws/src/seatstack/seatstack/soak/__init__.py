"""``seatstack soak``: a long graph run with periodic injected faults, and the bag checks
(the plant's record of what it applied, watchdog trips, bag integrity) shared with the fault
tests."""
from __future__ import annotations

from seatstack.soak.bagcheck import (ActuatorModel, Applied, Trip, applied_commands, bag_integrity,
                       passive_trips, plant_segments, rule_violations)

__all__ = ["ActuatorModel", "Applied", "Trip", "applied_commands", "bag_integrity",
           "passive_trips", "plant_segments", "rule_violations"]
