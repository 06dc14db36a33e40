"""The seat as a device (no rclpy): the rules every plant adapter follows, written once.

The simulator node, the hardware emulator and the ROS driver of a real seat each wrap these:

* :class:`CommandRules` -- which command is accepted (a command answers one sample k; it is
  refused if it answers no sample this device published, is older than the one held, or is
  not finite; it is limited to ``|u| <= u_limit``), and which command is applied over each
  step k -> k+1: *fresh* (it answers sample k), *held* (the newest accepted one), or u = 0
  (*passive*) once the newest accepted command answers a sample ``timeout_steps`` or more
  old: the fail-passive timeout, which the emulator calls its hardware watchdog. It counts
  device time in samples, so it holds the same in real time and in lockstep.
* :class:`SensorModel` -- the accelerometers (specific force, gravity included, REP 145),
  the stroke, and the dynamic tyre force with loss of contact (:mod:`.tyre`).
* :class:`SeatDevice` -- the plant state, the exact-ZOH step (:func:`.kernels.plant_step`),
  the rules and the sensors together, with the counters every adapter reports.

Reason codes of the applied command are those of ``/seat/applied``
(:mod:`seat_common.interfaces`, docs/interfaces.md).
"""
from __future__ import annotations

import math

import numpy as np

from seat_common.interfaces import (APPLIED_CONFLICT, APPLIED_FOREIGN, APPLIED_FRESH,
                                    APPLIED_HELD, APPLIED_INACTIVE, APPLIED_PASSIVE,
                                    APPLIED_REFUSED)

from .discrete import discretize
from .kernels import plant_step, seat_acceleration
from .model import FA, Z1, Z2, equilibrium_state
from .params import GRAVITY_M_S2, BusSeatParams
from .tyre import dynamic_tyre_force_n

__all__ = ["CommandRules", "SensorModel", "SeatDevice", "WINDOW_SAMPLES", "sample_of_stamp"]

#: the oldest sample a command may answer, counted back from the newest published one
WINDOW_SAMPLES = 1 << 14


def sample_of_stamp(stamp_ns: int, stamp0_ns: int, dt_ns: int) -> int:
    """The sample k whose stamp is ``stamp_ns`` (stamp of k = stamp0 + k dt), or -1 if the
    stamp is not on the sample grid."""
    k, rem = divmod(stamp_ns - stamp0_ns, dt_ns)
    return k if rem == 0 and k >= 0 else -1


class CommandRules:
    """Command acceptance and arbitration, and the fail-passive timeout.

    ``timeout_steps`` : u = 0 once the newest accepted command answers a sample this many
    steps old or older. ``u_limit`` : commands are limited to ``|u| <= u_limit`` [-] (<= 1).
    """

    def __init__(self, timeout_steps: int, u_limit: float = 1.0,
                 window: int = WINDOW_SAMPLES) -> None:
        if timeout_steps < 1:
            raise ValueError(f"timeout_steps must be >= 1, got {timeout_steps!r}")
        if not (0.0 < u_limit <= 1.0):
            raise ValueError(f"u_limit must be in (0, 1], got {u_limit!r}")
        self.timeout_steps = int(timeout_steps)
        self.u_limit = float(u_limit)
        self.window = int(window)
        self.counters = dict(cmd_foreign=0, cmd_late=0, cmd_nan=0, cmd_clamped=0,
                             missed_steps=0, passive_steps=0, fail_passive_steps=0,
                             fail_passive_events=0, conflict_steps=0, inactive_steps=0,
                             foreign_publisher=0)
        self.restart(0)

    def restart(self, first: int) -> None:
        """Forget every command: the next accepted one answers sample ``first`` or later."""
        self.first = int(first)
        self.j = self.first - 1        # sample the newest accepted command answers
        self.u = 0.0                   # its value [-], limited
        self.commanded_passive = False  # it asked for u = 0 (a passive request)
        self.saturated = False         # it was limited
        self.refused = 0               # commands refused so far (foreign, NaN)
        self._refused_seen = 0
        self._stranger = False         # a stranger's command was refused since the last step
        self.fail_passive = False      # in a fail-passive event (until a fresh command)
        self.timed_out = False         # the last step applied u = 0 by the timeout

    def offer(self, j: int, u: float, k: int, passive: bool = False) -> bool:
        """A command answering sample ``j`` arrives while sample ``k`` is the newest one
        published. Returns True if accepted (it becomes the one held)."""
        c = self.counters
        if j < self.first or j > k or k - j >= self.window:
            c["cmd_foreign"] += 1      # not computed from a sample this device published
            self.refused += 1
            return False
        if j <= self.j:
            c["cmd_late"] += 1         # older than the one held (reordered, duplicate)
            return False
        if passive:
            u = 0.0
        elif not math.isfinite(u):
            c["cmd_nan"] += 1
            self.refused += 1
            return False
        lim = self.u_limit
        self.saturated = u > lim or u < -lim
        if self.saturated:
            c["cmd_clamped"] += 1
            u = lim if u > lim else -lim
        self.j, self.u, self.commanded_passive = j, u, passive
        return True

    def refuse_stranger(self) -> None:
        """A command from a publisher other than the pinned controller
        (:class:`seat_common.publisher_pin.PublisherPin`): never applied, counted as
        ``foreign_publisher``, and the next step's record says so (reason foreign_publisher)."""
        self.counters["foreign_publisher"] += 1
        self._stranger = True

    def stranger_seen(self) -> bool:
        """True once per step after :meth:`refuse_stranger` (for an adapter that decides
        the reason itself, as the actuator driver does); clears the flag."""
        seen, self._stranger = self._stranger, False
        return seen

    def age(self, k: int) -> int:
        """Steps since the sample the newest accepted command answers (k + 1 - first if
        none was accepted)."""
        return k - self.j

    def select(self, k: int, conflict: bool = False,
               inactive: bool = False) -> tuple[float, int, int]:
        """The command applied over step k -> k+1: ``(u [-], reason code, age [steps])``,
        age -1 if no command was accepted yet. ``conflict`` (two commanders) forces u = 0.
        A stranger's command refused since the last step (:meth:`refuse_stranger`) makes
        the reason foreign_publisher unless u = 0 is passive; u is unchanged by it.
        ``inactive`` (the device's command path is off: a lifecycle deactivate) applies
        u = 0 whatever has arrived, and leaves the rest of the rules' state as it is.
        Sets :attr:`fail_passive` and :attr:`timed_out`; a new fail-passive event is counted
        once, until a fresh command ends it."""
        c = self.counters
        j = self.j
        stranger = self.stranger_seen()
        if inactive:
            c["inactive_steps"] += 1
            return 0.0, APPLIED_INACTIVE, (k - j if j >= self.first else -1)
        refused = self.refused != self._refused_seen
        self._refused_seen = self.refused
        self.timed_out = False
        if j == k:
            u = self.u
            self.fail_passive = False
            why = APPLIED_FRESH
        else:
            c["missed_steps"] += 1
            if k - j >= self.timeout_steps:
                if not self.fail_passive:
                    self.fail_passive = True
                    c["fail_passive_events"] += 1
                u = 0.0
                self.timed_out = True
                c["fail_passive_steps"] += 1
                why = APPLIED_PASSIVE
            elif j >= self.first:
                u = self.u
                why = APPLIED_REFUSED if refused else APPLIED_HELD
            else:                      # nothing accepted yet
                u = 0.0
                why = APPLIED_PASSIVE
        if self.commanded_passive and why != APPLIED_PASSIVE:
            why = APPLIED_PASSIVE      # the commander itself asked for u = 0 (u is 0)
        if stranger and why != APPLIED_PASSIVE:
            why = APPLIED_FOREIGN      # u is the controller's all the same
        if conflict:
            u = 0.0
            c["conflict_steps"] += 1
            why = APPLIED_CONFLICT
        if why == APPLIED_PASSIVE or why == APPLIED_CONFLICT:
            c["passive_steps"] += 1
        return u, why, (k - j if j >= self.first else -1)


class SensorModel:
    """What the seat's sensors read from the plant state x (7,) [SI].

    Accelerometers give specific force, gravity included (REP 145) [m/s^2]: the seat one with
    ``accel_bias``, both with white noise of standard deviation ``accel_noise_std`` from a
    generator seeded with ``noise_seed`` (one draw for the seat, then one for the floor, per
    sample).
    """

    _BLOCK = 4096

    def __init__(self, params: BusSeatParams, Ca: np.ndarray, Cb: np.ndarray,
                 accel_noise_std: float = 0.0, accel_bias: float = 0.0,
                 noise_seed: int = 0) -> None:
        self.params = params
        self.Ca, self.Cb = Ca, Cb
        self.noise_std = float(accel_noise_std)
        self.bias = float(accel_bias)
        self._rng = np.random.default_rng(noise_seed)
        self._noise = np.zeros(0)
        self._i = 0

    def _draw(self) -> float:
        if self.noise_std <= 0.0:
            return 0.0
        if self._i >= self._noise.shape[0]:
            self._noise = self._rng.normal(0.0, self.noise_std, self._BLOCK)
            self._i = 0
        v = self._noise[self._i]
        self._i += 1
        return float(v)

    def seat_accel(self, x: np.ndarray) -> float:
        """Seat accelerometer [m/s^2]: z1'' + g + bias + noise."""
        return seat_acceleration(self.Ca, x) + GRAVITY_M_S2 + self.bias + self._draw()

    def floor_accel(self, x: np.ndarray) -> float:
        """Seat-floor (bus body) accelerometer [m/s^2]: z2'' + g + noise."""
        return seat_acceleration(self.Cb, x) + GRAVITY_M_S2 + self._draw()

    @staticmethod
    def stroke(x: np.ndarray) -> float:
        """Suspension stroke z1 - z2 [m], positive = extended."""
        return float(x[Z1] - x[Z2])

    def tyre_dyn(self, x: np.ndarray, zeta_m: float) -> float:
        """Dynamic tyre force -k3 (z3 - zeta) [N] (eq. 26, positive-up signs)."""
        return float(dynamic_tyre_force_n(x, zeta_m, self.params))

    def lost_contact(self, tyre_dyn_n: float) -> bool:
        """True if the wheel has left the road: static plus dynamic tyre force <= 0."""
        return self.params.static_tyre_force_n + tyre_dyn_n <= 0.0


class SeatDevice:
    """Plant, rules and sensors of one seat, stepped at ``dt_s`` [s].

    ``step(k, zeta)`` applies :meth:`CommandRules.select` over k -> k+1 and integrates the
    exact ZOH model; ``sample(zeta)`` reads the sensors of the current state. :attr:`counters`
    holds the rules' counters plus ``steps`` and ``lost_contact_steps`` (samples read with
    the wheel off the road).
    """

    def __init__(self, params: BusSeatParams, dt_s: float, timeout_steps: int, *,
                 u_limit: float = 1.0, accel_noise_std: float = 0.0,
                 accel_bias: float = 0.0, noise_seed: int = 0) -> None:
        self.params = params
        self.dt_s = float(dt_s)
        self.model = discretize(params, dt_s)
        self.rules = CommandRules(timeout_steps, u_limit)
        self.sensors = SensorModel(params, self.model.Ca, self.model.Cb, accel_noise_std,
                                   accel_bias, noise_seed)
        self.counters = self.rules.counters
        self.counters.update(steps=0, lost_contact_steps=0)
        self.x = np.zeros(7)
        self._nxt = np.empty(7)

    def start(self, zeta0_m: float) -> np.ndarray:
        """Put the plant at rest on the road (static equilibrium at elevation zeta0 [m])."""
        self.x = equilibrium_state(zeta0_m)
        return self.x

    def step(self, k: int, zeta_m: float, conflict: bool = False,
             inactive: bool = False) -> tuple[float, int, int]:
        """Step k -> k+1 over road elevation ``zeta_m`` [m] with the command the rules
        select; returns what :meth:`CommandRules.select` returns."""
        u, why, age = self.rules.select(k, conflict, inactive)
        self.integrate(u, zeta_m)
        return u, why, age

    def integrate(self, u: float, zeta_m: float) -> None:
        """One step of the exact ZOH model with command u [-] and road zeta [m]."""
        m = self.model
        plant_step(m.Ad, m.Bd, m.Hd, self.x, u, zeta_m, self._nxt)
        self.x, self._nxt = self._nxt, self.x
        self.counters["steps"] += 1

    def sample(self, zeta_m: float) -> tuple[float, float, float, float]:
        """Sensors of the current state: ``(seat accel, floor accel [m/s^2], stroke [m],
        dynamic tyre force [N])``; counts a lost-contact sample."""
        s, x = self.sensors, self.x
        tyre = s.tyre_dyn(x, zeta_m)
        if s.lost_contact(tyre):
            self.counters["lost_contact_steps"] += 1
        return s.seat_accel(x), s.floor_accel(x), s.stroke(x), tyre

    @property
    def actuator_force_n(self) -> float:
        """Actuator force F_a [N] (a state of eq. 4)."""
        return float(self.x[FA])
