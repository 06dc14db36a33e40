"""State estimation from the signals a real seat measures: a steady-state discrete Kalman filter.

The paper's LQR feeds back all seven plant states. A real seat measures none of the absolute
positions: it has a seat accelerometer, a stroke sensor and a floor accelerometer, and maybe a
load cell on the actuator. This module designs (with python-control) a steady-state Kalman
filter at the control rate that estimates the states from those signals, and holds the one
compiled filter step (:func:`kf_step`) that :class:`seat_control.kalman.SteadyStateKalman`
runs, the object both the offline closed loop and a controller node step.

Estimator state (n = 9), SI, positive up: the plant state of :mod:`seat_sim.model`, the road
and an unmodelled seat-suspension force::

    x_hat = [z1, z1dot, z2, z2dot, z3, z3dot, Fa, zeta, Fd]   (m, m/s, m, m/s, m, m/s, N, m, N)

Road model
----------
With waviness w = 2 the ISO 8608 road elevation under the tyre at speed v is, in time, a random
walk: its velocity is white with *two-sided* intensity (E[zeta_dot(t) zeta_dot(s)] = q delta(t-s))

    q = 2 pi^2 Phi(n0) n0^2 v        [m^2/s]

i.e. one-sided PSD (2 pi)^2 Phi(n0) n0^2 v (check: the random walk's one-sided elevation PSD
2 q / (2 pi f)^2 = Phi(n0) n0^2 v / f^2 = Phi(f/v)/v, eq. 23 mapped to time). A pure random walk
makes the common level of the masses and the road unobservable (see :func:`observability`),
so the filter uses the first-order shaping filter with a corner ``n_c`` [cycles/m]::

    zeta_dot = -a zeta + w,   a = 2 pi n_c v,   E[w w] = q delta

whose one-sided PSD Phi(n0) n0^2 v / (f^2 + (n_c v)^2) equals the ISO PSD above ``n_c v``
and is flat below it. Sampled exactly at dt: zeta[k+1] = phi zeta[k] + w_k, phi = exp(-a dt),
var(w_k) = q (1 - phi^2) / (2 a). The plant holds zeta over a step (ZOH), as the simulator does.
The absolute positions are then estimated as "leaky" inertial positions, bounded (not
drifting). The corner is a tuning knob: the ISO band's own lower edge (0.011 cycles/m) is the
faithful choice, but the default ``n_c = n0 = 0.1`` cycles/m lets the absolute-level estimate
relax faster, which keeps it apart from the accelerometer biases and from seat-model errors:
closer to full-state LQR and more robust (docs/estimation.md, "Tuning"). ``road_corner_cycles_m = 0`` selects the pure random walk, which
has no steady-state filter (:class:`~seat_control.errors.EstimatorError`); use it with
:func:`estimator_model` and :func:`covariance_history` to show the drift.

More process-noise inputs stand for what the model does not know:

* the actuator force deviates from the first-order model of eq. (4) (friction, gain error);
  ``actuator_noise_n`` is the stationary RMS of that deviation [N] (default 20 N, about 3 % of
  ka; an assumption);
* ``Fd`` is a slowly varying force between seat and floor that the model lacks (seat wear
  changes k1 and c1, friction, a driver pushing on the floor); it acts like Fa (+Fd on m1,
  -Fd on m2) and is a random walk of intensity ``force_drift_n_sqrt_s`` [N/sqrt(s)]
  (default 1000). Without it a softer (worn) seat can make the loop with the paper's gain
  unstable (at 50 % k1, c1 with the default corner, at 80 % with the ISO-band corner): the
  static force mismatch has nowhere to go but the weakly observable absolute level, which
  the gain sum K_z1 + K_z2 + K_z3 = 10.5 per m feeds back (docs/estimation.md);
* each accelerometer has a bias, a random walk of intensity ``accel_bias_drift_m_s2_sqrt_s``
  [m/s^2/sqrt(s)] (default 1e-3); without it a constant offset is double-integrated into the
  absolute level (0.1 m/s^2 on one accelerometer moves the seat's static position by 5 to
  14 cm with the default corner: into its stops).

Sensors and measurement order
-----------------------------
``y`` holds the sensors in the order of :attr:`SensorSpec.sensors`; see :data:`SENSORS` for
the names, units, default noise (RMS of the sampled noise at the control rate) and where the
defaults come from. Accelerations are kinematic (gravity removed: a node subtracts g from the
accelerometer's specific force).

Filter (one control tick, ``kf_step``)
--------------------------------------
::

    x_filt = x_pred + M (y[k] - C x_pred)          # measurement update, x_hat[k|k]
    u[k]   = sat(-K . x_filt)                      # control from the estimate
    x_pred = A x_filt + B u[k]                     # time update, x_hat[k+1|k]

with ``M = P C^T (C P C^T + R)^-1`` from the a-priori steady-state covariance ``P`` of
``control.dlqe``; python-control's predictor gain is ``L = A M``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from road_profile.iso8608 import RoadClass, road_class as _road_class
from seat_sim.discrete import discretize
from seat_sim.model import FA, N_STATES, STATE_NAMES, STATE_UNITS, Z1, Z1D, Z2, Z2D, Z3, Z3D
from seat_sim.model import continuous_model
from seat_sim.params import TABLE1, BusSeatParams

from .feedback import feedback_command, level_feedback
from .errors import EstimatorError
from .lqr import PAPER_WEIGHTS, BrysonWeights

__all__ = [
    "SensorInfo", "SENSORS", "REAL_SENSORS", "DEFAULT_SENSORS", "SensorSpec", "seat_kit",
    "N_EST", "ZETA", "FD", "EST_STATE_NAMES", "EST_STATE_UNITS", "DEFAULT_DESIGN_ROAD_CLASS",
    "DEFAULT_ROAD_CORNER_CYCLES_M", "DEFAULT_ACTUATOR_NOISE_N", "DEFAULT_FORCE_DRIFT_N_SQRT_S",
    "DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S", "ACCELEROMETERS",
    "road_velocity_intensity", "measurement_matrix", "EstimatorModel", "estimator_model",
    "KalmanDesign", "design_kalman", "ObservabilityReport", "observability",
    "covariance_history", "RELATIVE_NAMES", "relative_coordinates", "relative_model",
    "LQGDesign", "LQG_WEIGHTS", "design_lqg", "gain_on_estimate",
    "kf_update", "kf_predict", "kf_step", "kf_step_level", "run_filter", "filter_record",
    "warm_up",
]

#: Number of physical estimator states: the 7 plant states, the road elevation and the force
#: drift. A design adds one bias state per accelerometer after these (n = N_EST + n_acc).
N_EST = N_STATES + 2
#: Index of the road elevation in the estimator state.
ZETA = N_STATES
#: Index of the unmodelled seat-suspension force (drift) in the estimator state.
FD = N_STATES + 1
EST_STATE_NAMES = STATE_NAMES + ("zeta", "Fd")
EST_STATE_UNITS = STATE_UNITS + ("m", "N")
#: Road class the filter is designed for by default. The filter never knows the road it is on;
#: designing for the roughest class of the paper's study (more process noise, so more trust in
#: the sensors) is closer to full-state LQR on every class and more robust to seat wear than
#: a filter matched to the road (docs/estimation.md, "Tuning").
DEFAULT_DESIGN_ROAD_CLASS = "D"
#: Corner n_c of the road shaping filter [cycles/m]: ISO 8608's reference n0 (a tuning value;
#: the synthetic road's band starts at 0.011, see the module docstring).
DEFAULT_ROAD_CORNER_CYCLES_M = 0.1
#: Stationary RMS deviation of the real actuator force from the model of eq. (4) [N].
DEFAULT_ACTUATOR_NOISE_N = 20.0
#: Random-walk intensity of the unmodelled seat-suspension force Fd [N/sqrt(s)].
DEFAULT_FORCE_DRIFT_N_SQRT_S = 1000.0
#: Random-walk intensity of each accelerometer's bias [m/s^2/sqrt(s)] (0 = no bias states).
DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S = 1e-3
#: Accelerometer sensors, which get a bias state each.
ACCELEROMETERS = ("seat_accel", "floor_accel", "axle_accel")


class SensorInfo(NamedTuple):
    """One sensor kind: unit, default noise RMS (SI, at the control rate), design floor, text.

    ``floor_rms`` is the smallest RMS the *design* uses (a noise-free sensor would make the
    Riccati equation singular); the simulation uses the value given, 0 included.
    ``real`` is False for the idealised direct state measurements (analysis and tests only).
    """

    unit: str
    default_rms: float
    floor_rms: float
    description: str
    real: bool


#: Every sensor name accepted by :class:`SensorSpec`. Default noise levels are assumptions
#: (typical datasheet values, to be replaced by the fitted part's own; see docs/estimation.md).
SENSORS: Mapping[str, SensorInfo] = {
    "seat_accel": SensorInfo(
        "m/s^2", 0.02, 1e-6,
        "seat vertical acceleration z1ddot (accelerometer on the seat pan, gravity removed); "
        "0.02 m/s^2 RMS over a 1 kHz noise bandwidth is ~63 ug/sqrt(Hz), a mid-grade MEMS part",
        True),
    "stroke": SensorInfo(
        "m", 2e-4, 1e-9,
        "seat suspension stroke z1 - z2 (linear position sensor between seat and floor); "
        "0.2 mm RMS, ~0.1 % of a 150-200 mm range (potentiometric/magnetostrictive + 12-bit ADC)",
        True),
    "floor_accel": SensorInfo(
        "m/s^2", 0.02, 1e-6,
        "floor (bus body) vertical acceleration z2ddot (second accelerometer at the seat base, "
        "gravity removed); same part as the seat accelerometer", True),
    "force": SensorInfo(
        "N", 2.0, 1e-6,
        "actuator force Fa (load cell or drive current); 2 N RMS, ~0.1-0.2 % of a 1-2 kN cell",
        True),
    "axle_accel": SensorInfo(
        "m/s^2", 0.05, 1e-6,
        "unsprung mass (axle) vertical acceleration z3ddot; not in the seat kit, an extra "
        "sensor a bus may have (ECAS); 0.05 m/s^2 RMS", True),
    **{name: SensorInfo(unit, 0.0, floor, f"idealised direct measurement of the state {name}",
                        False)
       for name, unit, floor in zip(STATE_NAMES, STATE_UNITS,
                                    (1e-9, 1e-8, 1e-9, 1e-8, 1e-9, 1e-8, 1e-6))},
}
#: Sensors a real seat can have.
REAL_SENSORS = tuple(k for k, v in SENSORS.items() if v.real)
#: The seat kit: seat accelerometer, stroke sensor, floor accelerometer.
DEFAULT_SENSORS = ("seat_accel", "stroke", "floor_accel")


def _finite(v) -> bool:
    if isinstance(v, bool):
        return False
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class SensorSpec:
    """The sensor set of the estimator and the noise of each sensor.

    Parameters
    ----------
    sensors : tuple of str
        Sensor names (keys of :data:`SENSORS`), in the order of the measurement vector ``y``.
        Default: ``("seat_accel", "stroke", "floor_accel")``; add ``"force"`` when the driver
        reports the actuator force.
    noise_rms : tuple of float, mapping, or None
        RMS of each sensor's white noise as sampled at the control rate, in the sensor's SI
        unit (m/s^2, m, N), finite and >= 0. A tuple gives one value per sensor; a mapping
        ``{name: rms}`` overrides the defaults of the named sensors; None uses the defaults
        of :data:`SENSORS`. Stored as a tuple.

    Raises
    ------
    EstimatorError
        Unknown or repeated sensor, empty set, wrong number of noise values, negative or
        non-finite noise.
    """

    sensors: tuple[str, ...] = DEFAULT_SENSORS
    noise_rms: tuple[float, ...] | Mapping[str, float] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.sensors, str):
            raise EstimatorError(
                f"sensors must be a sequence of sensor names, got the str {self.sensors!r}")
        names = tuple(self.sensors)
        if not names:
            raise EstimatorError("sensors must name at least one sensor; known: "
                                 + ", ".join(SENSORS))
        for s in names:
            if s not in SENSORS:
                raise EstimatorError(f"unknown sensor {s!r}; known: {', '.join(SENSORS)}")
        dup = sorted({s for s in names if names.count(s) > 1})
        if dup:
            raise EstimatorError(f"sensor {dup[0]!r} is listed more than once in sensors")
        nz = self.noise_rms
        if nz is None:
            values = tuple(SENSORS[s].default_rms for s in names)
        elif isinstance(nz, Mapping):
            for k in nz:
                if k not in names:
                    raise EstimatorError(
                        f"noise_rms names sensor {k!r}, which is not in sensors {names}")
            values = tuple(nz.get(s, SENSORS[s].default_rms) for s in names)
        else:
            values = tuple(nz)
            if len(values) != len(names):
                raise EstimatorError(
                    f"noise_rms must have {len(names)} values (one per sensor), got "
                    f"{len(values)}")
        for s, v in zip(names, values):
            if not _finite(v) or float(v) < 0.0:
                raise EstimatorError(
                    f"noise_rms of sensor {s!r} must be a finite number >= 0 "
                    f"{SENSORS[s].unit}, got {v!r}")
        object.__setattr__(self, "sensors", names)
        object.__setattr__(self, "noise_rms", tuple(float(v) for v in values))

    @property
    def n(self) -> int:
        """Number of measurements m."""
        return len(self.sensors)

    @property
    def units(self) -> tuple[str, ...]:
        """SI unit of each measurement."""
        return tuple(SENSORS[s].unit for s in self.sensors)

    @property
    def is_real(self) -> bool:
        """True when every sensor is one a real seat can carry (no idealised state sensor)."""
        return all(SENSORS[s].real for s in self.sensors)

    def design_rms(self) -> np.ndarray:
        """(m,) noise RMS used by the design: ``max(noise_rms, floor_rms)`` [SI]."""
        return np.array([max(v, SENSORS[s].floor_rms)
                         for s, v in zip(self.sensors, self.noise_rms)])

    def scaled(self, factor: float) -> "SensorSpec":
        """The same sensors with every noise RMS multiplied by ``factor`` (>= 0)."""
        if not _finite(factor) or factor < 0:
            raise EstimatorError(f"noise scale factor must be a finite number >= 0, got "
                                 f"{factor!r}")
        return SensorSpec(self.sensors, tuple(v * factor for v in self.noise_rms))

    @classmethod
    def all_states(cls, noise_rms: float = 0.0) -> "SensorSpec":
        """Idealised sensors of all seven plant states, each with noise ``noise_rms`` [SI]."""
        return cls(STATE_NAMES, (noise_rms,) * N_STATES)


def seat_kit(force: bool = False) -> SensorSpec:
    """The sensors of a real seat, with default noise: seat and floor accelerometers and the
    stroke, plus the actuator force (load cell or drive current) with ``force``. The
    controller node's ``estimator: kalman`` uses this set (``kalman_force_sensor``)."""
    return SensorSpec(DEFAULT_SENSORS + (("force",) if force else ()))


def road_velocity_intensity(road: str | RoadClass, speed_kmh: float) -> float:
    """Two-sided intensity q of the white road velocity for ISO 8608 waviness 2 [m^2/s].

    ``q = 2 pi^2 Phi(n0) n0^2 v`` with v [m/s]: E[zeta_dot(t) zeta_dot(s)] = q delta(t - s);
    the one-sided PSD of the road velocity is 2 q = (2 pi)^2 Phi(n0) n0^2 v [m^2/s^2/Hz].

    Raises
    ------
    EstimatorError
        Non-positive speed, or waviness other than 2 (no white-velocity shaping then).
    RoadError
        Unknown road class name.
    """
    rc = _road_class(road)
    if not _finite(speed_kmh) or float(speed_kmh) <= 0.0:
        raise EstimatorError(f"speed_kmh must be a finite number > 0 km/h, got {speed_kmh!r}")
    if abs(rc.waviness - 2.0) > 1e-12:
        raise EstimatorError(f"road class {rc.name!r} has waviness {rc.waviness:g}; the "
                             "white-velocity road model needs w = 2")
    v = float(speed_kmh) / 3.6
    return 2.0 * math.pi**2 * rc.phi_n0_m3 * rc.n0_cycles_m**2 * v


def measurement_matrix(params: BusSeatParams = TABLE1,
                       sensors: SensorSpec | None = None) -> np.ndarray:
    """Rows giving each sensor's noise-free reading from the estimator state.

    Parameters
    ----------
    params : BusSeatParams
        Plant parameters (accelerations are rows of the continuous A of eqs. 1-4).
    sensors : SensorSpec, optional
        Default :class:`SensorSpec` ().

    Returns
    -------
    C : (m, 9) ndarray
        ``y = C [x; zeta; Fd]`` in the units of ``sensors.units``. No feedthrough (Fa is a
        state). The load cell reads Fa only; the accelerometers feel Fd like Fa.
    """
    sensors = SensorSpec() if sensors is None else sensors
    ss = continuous_model(params)
    C = np.zeros((sensors.n, N_EST))
    for i, s in enumerate(sensors.sensors):
        if s == "seat_accel":
            C[i, :N_STATES] = ss.A[Z1D]
            C[i, FD] = ss.A[Z1D, FA]
        elif s == "floor_accel":
            C[i, :N_STATES] = ss.A[Z2D]
            C[i, FD] = ss.A[Z2D, FA]
        elif s == "axle_accel":
            C[i, :N_STATES] = ss.A[Z3D]
            C[i, ZETA] = ss.H[Z3D, 0]
        elif s == "stroke":
            C[i, Z1], C[i, Z2] = 1.0, -1.0
        elif s == "force":
            C[i, FA] = 1.0
        else:  # idealised state sensor
            C[i, STATE_NAMES.index(s)] = 1.0
    return C


class EstimatorModel(NamedTuple):
    """Discrete model the filter is designed on: ``x[k+1] = A x + B u + G w``, ``y = C x + v``.

    n = 9 + (number of accelerometers when bias states are on). A : (n, n); B : (n,) command
    column [per unit command]; G : (n, p) process-noise input; Qw : (p, p) covariance of w per
    step (road increment [m^2], Fd increment [N^2], bias increments [(m/s^2)^2], actuator
    force [N^2]); C : (m, n); R : (m, m) design measurement covariance [SI^2];
    q_road : road-velocity intensity [m^2/s]; road_pole : phi of the road state [-];
    dt_s : step [s]; state_names, state_units : (n,) names and SI units of the states.
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    Qw: np.ndarray
    C: np.ndarray
    R: np.ndarray
    q_road: float
    road_pole: float
    dt_s: float
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]


def _check_common(speed_kmh, dt_s, road_corner_cycles_m, actuator_noise_n,
                  force_drift_n_sqrt_s, accel_bias_drift) -> None:
    if not _finite(speed_kmh) or float(speed_kmh) <= 0.0:
        raise EstimatorError(f"speed_kmh must be a finite number > 0 km/h, got {speed_kmh!r}")
    if not _finite(dt_s) or float(dt_s) <= 0.0:
        raise EstimatorError(f"dt_s must be a finite number > 0 s, got {dt_s!r}")
    if not _finite(road_corner_cycles_m) or float(road_corner_cycles_m) < 0.0:
        raise EstimatorError(f"road_corner_cycles_m must be a finite number >= 0 cycles/m, "
                             f"got {road_corner_cycles_m!r}")
    if not _finite(actuator_noise_n) or float(actuator_noise_n) < 0.0:
        raise EstimatorError(f"actuator_noise_n must be a finite number >= 0 N, got "
                             f"{actuator_noise_n!r}")
    if not _finite(force_drift_n_sqrt_s) or float(force_drift_n_sqrt_s) <= 0.0:
        raise EstimatorError(f"force_drift_n_sqrt_s must be a finite number > 0 N/sqrt(s), "
                             f"got {force_drift_n_sqrt_s!r}")
    if not _finite(accel_bias_drift) or float(accel_bias_drift) < 0.0:
        raise EstimatorError(f"accel_bias_drift_m_s2_sqrt_s must be a finite number >= 0 "
                             f"m/s^2/sqrt(s), got {accel_bias_drift!r}")


def _held_force_column(params: BusSeatParams, dt: float) -> np.ndarray:
    """(7,) exact ZOH effect over one step of a force held between seat and floor [per N]."""
    from scipy.linalg import expm

    A = continuous_model(params).A
    b = np.zeros(N_STATES)
    b[Z1D], b[Z2D] = A[Z1D, FA], A[Z2D, FA]       # +1/m1 on the seat, -1/m2 on the body
    Mx = np.zeros((N_STATES + 1, N_STATES + 1))
    Mx[:N_STATES, :N_STATES] = A
    Mx[:N_STATES, N_STATES] = b
    return expm(Mx * dt)[:N_STATES, N_STATES]


def estimator_model(params: BusSeatParams = TABLE1, sensors: SensorSpec | None = None,
                    road_class: str | RoadClass = DEFAULT_DESIGN_ROAD_CLASS,
                    speed_kmh: float = 100.0, dt_s: float = 1e-3, *,
                    road_corner_cycles_m: float = DEFAULT_ROAD_CORNER_CYCLES_M,
                    actuator_noise_n: float = DEFAULT_ACTUATOR_NOISE_N,
                    force_drift_n_sqrt_s: float = DEFAULT_FORCE_DRIFT_N_SQRT_S,
                    accel_bias_drift_m_s2_sqrt_s: float = DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S
                    ) -> EstimatorModel:
    """Build the augmented discrete model of the filter (see the module docstring).

    Parameters as :func:`design_kalman`. ``road_corner_cycles_m = 0`` gives the pure random
    walk (not detectable: use it for analysis, :func:`observability`,
    :func:`covariance_history`).

    Returns
    -------
    EstimatorModel
    """
    sensors = SensorSpec() if sensors is None else sensors
    if not isinstance(sensors, SensorSpec):
        raise EstimatorError(f"sensors must be a SensorSpec, got {type(sensors).__name__}")
    if not isinstance(params, BusSeatParams):
        raise EstimatorError(f"params must be a BusSeatParams, got {type(params).__name__}")
    _check_common(speed_kmh, dt_s, road_corner_cycles_m, actuator_noise_n,
                  force_drift_n_sqrt_s, accel_bias_drift_m_s2_sqrt_s)
    q = road_velocity_intensity(road_class, speed_kmh)
    dt = float(dt_s)
    dm = discretize(params, dt)
    v = float(speed_kmh) / 3.6
    a = 2.0 * math.pi * float(road_corner_cycles_m) * v            # [1/s]
    if a > 0.0:
        phi = math.exp(-a * dt)
        var_road = q * (-math.expm1(-2.0 * a * dt)) / (2.0 * a)   # q (1 - phi^2) / (2a)
    else:
        phi, var_road = 1.0, q * dt
    biased = ([i for i, s_ in enumerate(sensors.sensors) if s_ in ACCELEROMETERS]
              if accel_bias_drift_m_s2_sqrt_s > 0.0 else [])
    n = N_EST + len(biased)
    names = EST_STATE_NAMES + tuple(f"bias_{sensors.sensors[i]}" for i in biased)
    units = EST_STATE_UNITS + ("m/s^2",) * len(biased)
    A = np.zeros((n, n))
    A[:N_STATES, :N_STATES] = dm.Ad
    A[:N_STATES, ZETA] = dm.Hd
    A[:N_STATES, FD] = _held_force_column(params, dt)
    A[ZETA, ZETA] = phi
    A[FD, FD] = 1.0
    B = np.zeros(n)
    B[:N_STATES] = dm.Bd
    cols = [ZETA, FD]
    var = [var_road, float(force_drift_n_sqrt_s) ** 2 * dt]
    C = np.zeros((sensors.n, n))
    C[:, :N_EST] = measurement_matrix(params, sensors)
    for j, i in enumerate(biased):                  # bias_j: random walk added to sensor i
        A[N_EST + j, N_EST + j] = 1.0
        C[i, N_EST + j] = 1.0
        cols.append(N_EST + j)
        var.append(float(accel_bias_drift_m_s2_sqrt_s) ** 2 * dt)
    if actuator_noise_n > 0.0:
        phi_a = dm.Ad[FA, FA]
        cols.append(FA)
        var.append(float(actuator_noise_n) ** 2 * (1.0 - phi_a * phi_a))
    G = np.zeros((n, len(cols)))
    for j, c in enumerate(cols):
        G[c, j] = 1.0
    R = np.diag(sensors.design_rms() ** 2)
    return EstimatorModel(np.ascontiguousarray(A), B, G, np.diag(var), np.ascontiguousarray(C),
                          R, q, phi, dt, names, units)


@dataclass(frozen=True, eq=False)
class KalmanDesign:
    """Steady-state discrete Kalman filter from :func:`design_kalman`.

    n = 9 + one bias state per accelerometer: 11 for the seat kit (biases of the seat and
    floor accelerometers); see :attr:`state_names`.

    Attributes
    ----------
    A : (n, n) ndarray
        Estimator transition (plant ZOH ``Ad``; road column ``Hd``; held-force column for Fd;
        road pole; random walks of Fd and of the biases).
    B : (n,) ndarray
        Command column [state units per unit command].
    G : (n, p) ndarray, Qw : (p, p) ndarray
        Process-noise input and covariance per step (road [m^2], Fd [N^2], biases
        [(m/s^2)^2], actuator [N^2]).
    C : (m, n) ndarray
        Measurement matrix, rows in the order of ``sensors.sensors``.
    R : (m, m) ndarray
        Measurement covariance used by the design [SI^2] (floors applied).
    L : (n, m) ndarray
        python-control's predictor gain: ``x[k+1|k] = A x[k|k-1] + B u + L (y - C x[k|k-1])``.
    M : (n, m) ndarray
        Measurement-update gain ``P C^T (C P C^T + R)^-1`` used by :func:`kf_step`; L = A M.
    P, P_filt : (n, n) ndarray
        Steady-state a-priori and a-posteriori error covariances [SI^2].
    poles : (n,) complex ndarray
        Estimator poles, eig(A - L C) [-] (z-plane).
    noise_rms : (m,) ndarray
        Sensor noise RMS as given (simulation) [SI].
    sensors, params, road_class, speed_kmh, dt_s, road_corner_cycles_m, actuator_noise_n,
    force_drift_n_sqrt_s, accel_bias_drift_m_s2_sqrt_s
        The design inputs; ``q_road`` the road-velocity intensity [m^2/s].
    state_names, state_units : tuple of str
        (n,) names and SI units of the estimator states.
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    Qw: np.ndarray
    C: np.ndarray
    R: np.ndarray
    L: np.ndarray
    M: np.ndarray
    P: np.ndarray
    P_filt: np.ndarray
    poles: np.ndarray
    noise_rms: np.ndarray
    sensors: SensorSpec
    params: BusSeatParams
    road_class: str
    speed_kmh: float
    dt_s: float
    road_corner_cycles_m: float
    actuator_noise_n: float
    force_drift_n_sqrt_s: float
    accel_bias_drift_m_s2_sqrt_s: float
    q_road: float
    state_names: tuple[str, ...] = field(default=EST_STATE_NAMES)
    state_units: tuple[str, ...] = field(default=EST_STATE_UNITS)

    @property
    def n_states(self) -> int:
        """Estimator states n."""
        return self.A.shape[0]

    @property
    def n_outputs(self) -> int:
        """Measurements m."""
        return self.C.shape[0]

    def steady_state_std(self) -> np.ndarray:
        """(n,) a-posteriori RMS estimation error predicted by the design [SI units]."""
        return np.sqrt(np.clip(np.diag(self.P_filt), 0.0, None))

    def initial_estimate(self, level_m: float = 0.0) -> np.ndarray:
        """(n,) estimate of a seat at rest with every mass and the road at ``level_m`` [m]."""
        x = np.zeros(self.n_states)
        x[[Z1, Z2, Z3, ZETA]] = float(level_m)
        return x


def design_kalman(params: BusSeatParams = TABLE1, sensors: SensorSpec | None = None,
                  road_class: str | RoadClass = DEFAULT_DESIGN_ROAD_CLASS,
                  speed_kmh: float = 100.0, dt_s: float = 1e-3, *,
                  road_corner_cycles_m: float = DEFAULT_ROAD_CORNER_CYCLES_M,
                  actuator_noise_n: float = DEFAULT_ACTUATOR_NOISE_N,
                  force_drift_n_sqrt_s: float = DEFAULT_FORCE_DRIFT_N_SQRT_S,
                  accel_bias_drift_m_s2_sqrt_s: float = DEFAULT_ACCEL_BIAS_DRIFT_M_S2_SQRT_S
                  ) -> KalmanDesign:
    """Design the steady-state Kalman filter with ``control.dlqe``.

    Parameters
    ----------
    params : BusSeatParams
        Plant the filter's model uses (Table 1 by default).
    sensors : SensorSpec, optional
        Sensor set and noise; default the seat kit (seat and floor accelerometers, stroke).
    road_class : str or RoadClass
        ISO 8608 class of the road process noise (``"A"``..``"D"``, ``"ISO-A"``..); default
        :data:`DEFAULT_DESIGN_ROAD_CLASS` ("D"), whatever road the bus is on.
    speed_kmh : float
        Bus speed [km/h], > 0 (the road noise scales with it).
    dt_s : float
        Control period [s] (1e-3: 1 kHz).
    road_corner_cycles_m : float, keyword
        Corner n_c of the road shaping filter [cycles/m], > 0 (0 = pure random walk, which
        has no steady-state filter and raises).
    actuator_noise_n : float, keyword
        Stationary RMS deviation of the actuator force from eq. (4) [N], >= 0.
    force_drift_n_sqrt_s : float, keyword
        Random-walk intensity of the unmodelled seat-suspension force Fd [N/sqrt(s)], > 0.
    accel_bias_drift_m_s2_sqrt_s : float, keyword
        Random-walk intensity of each accelerometer's bias [m/s^2/sqrt(s)], >= 0; 0 removes
        the bias states (then a constant accelerometer offset drives the absolute level).

    Returns
    -------
    KalmanDesign

    Raises
    ------
    EstimatorError
        Bad input (names it), or no stabilising Riccati solution (undetectable pair, e.g. the
        random-walk road whose absolute level is unobservable).
    RoadError
        Unknown road class.
    """
    import control  # python-control, imported here as in lqr.py

    sensors = SensorSpec() if sensors is None else sensors
    mdl = estimator_model(params, sensors, road_class, speed_kmh, dt_s,
                          road_corner_cycles_m=road_corner_cycles_m,
                          actuator_noise_n=actuator_noise_n,
                          force_drift_n_sqrt_s=force_drift_n_sqrt_s,
                          accel_bias_drift_m_s2_sqrt_s=accel_bias_drift_m_s2_sqrt_s)
    hint = ("road_corner_cycles_m = 0 makes the road a pure random walk, whose common level "
            "with the three masses is unobservable; give road_corner_cycles_m > 0"
            if road_corner_cycles_m == 0 else
            f"either sensors {sensors.sensors} leave a mode undetectable or the ratio of "
            "process to sensor noise is too extreme for the solver")
    try:
        L, P, E = control.dlqe(mdl.A, mdl.G, mdl.C, mdl.Qw, mdl.R)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        raise EstimatorError(f"no steady-state Kalman filter: {hint} "
                             f"({type(exc).__name__}: {str(exc).split('.')[0]})") from None
    L = np.asarray(L, dtype=float)
    P = np.asarray(P, dtype=float)
    S = mdl.C @ P @ mdl.C.T + mdl.R
    M = np.linalg.solve(S, mdl.C @ P).T                     # P C^T S^-1 (S, P symmetric)
    P_filt = P - M @ S @ M.T
    P_filt = 0.5 * (P_filt + P_filt.T)
    poles = np.asarray(E)
    rho = float(np.max(np.abs(poles)))
    if not (np.all(np.isfinite(M)) and rho < 1.0 - 1e-9):
        raise EstimatorError(f"no stable steady-state Kalman filter (max |pole| = {rho:.9f}): "
                             f"{hint}")
    rc = _road_class(road_class)
    return KalmanDesign(
        A=mdl.A, B=mdl.B, G=mdl.G, Qw=mdl.Qw, C=mdl.C, R=mdl.R, L=L,
        M=np.ascontiguousarray(M), P=P, P_filt=P_filt, poles=poles,
        noise_rms=np.array(sensors.noise_rms), sensors=sensors, params=params,
        road_class=rc.name, speed_kmh=float(speed_kmh), dt_s=float(dt_s),
        road_corner_cycles_m=float(road_corner_cycles_m),
        actuator_noise_n=float(actuator_noise_n),
        force_drift_n_sqrt_s=float(force_drift_n_sqrt_s),
        accel_bias_drift_m_s2_sqrt_s=float(accel_bias_drift_m_s2_sqrt_s), q_road=mdl.q_road,
        state_names=mdl.state_names, state_units=mdl.state_units)


# ------------------------------------------------------------------ observability analysis

#: Typical magnitude of a state of each unit (scaling of the rank test) [SI].
_TYPICAL = {"m": 5e-3, "m/s": 5e-2, "N": 50.0, "m/s^2": 1e-2}


class ObservabilityReport(NamedTuple):
    """Result of :func:`observability`.

    rank : rank of the observability matrix; n : states; singular_values : (n,) of the
    scaled observability matrix, descending [-]; unobservable : (n, n - rank) basis of the
    unobservable subspace, columns unit-norm in physical units; eigenvalues : (n,) of A;
    pbh_margin : (n,) smallest singular value of the scaled ``[lambda I - A; C]`` per
    eigenvalue [-] (0: that mode is unobservable; small: weakly observable).
    """

    rank: int
    n: int
    singular_values: np.ndarray
    unobservable: np.ndarray
    eigenvalues: np.ndarray
    pbh_margin: np.ndarray


def observability(A: np.ndarray, C: np.ndarray, dt_s: float | None = None,
                  tol: float = 1e-9, units: tuple[str, ...] | None = None
                  ) -> ObservabilityReport:
    """Observability of the pair (A, C): Kalman rank (python-control ``obsv``) and PBH test.

    Parameters
    ----------
    A : (n, n) array_like
        Discrete transition (give ``dt_s``) or continuous dynamics (``dt_s=None``).
    C : (m, n) array_like
        Measurement matrix.
    dt_s : float, optional
        Step of a discrete A [s]; the rank is then taken on (A - I)/dt_s, which has the same
        observable subspace and is far better conditioned at 1 kHz.
    tol : float
        Relative singular-value threshold of the rank.
    units : tuple of str, optional
        SI unit of each state (``EstimatorModel.state_units``), to scale the states by a
        typical magnitude; default: the units of the 9 physical estimator states, then
        m/s^2 (biases); no scaling for other sizes given without units.

    Returns
    -------
    ObservabilityReport
    """
    import control

    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    n = A.shape[0]
    if units is None and n >= N_EST:
        units = EST_STATE_UNITS + ("m/s^2",) * (n - N_EST)
    scale = (np.array([_TYPICAL.get(u, 1.0) for u in units]) if units is not None
             else np.ones(n))
    Sd = np.diag(scale)
    As = np.linalg.solve(Sd, A @ Sd)
    Cs = C @ Sd
    rn = np.linalg.norm(Cs, axis=1, keepdims=True)
    Cs = Cs / np.where(rn > 0, rn, 1.0)
    Ad = (As - np.eye(n)) / dt_s if dt_s else As
    Ad = Ad / max(1.0, np.max(np.abs(np.linalg.eigvals(Ad))))
    O = np.asarray(control.obsv(Ad, Cs))
    _, sv, Vt = np.linalg.svd(O)
    rank = int(np.sum(sv > tol * sv[0]))
    null = Sd @ Vt[rank:].T
    if null.size:
        null = null / np.linalg.norm(null, axis=0, keepdims=True)
    eig = np.linalg.eigvals(A)
    margin = np.empty(n)
    for i, lam in enumerate(eig):
        Mx = np.vstack([lam * np.eye(n) - As, Cs])
        margin[i] = np.linalg.svd(Mx, compute_uv=False)[-1]
    return ObservabilityReport(rank, n, sv, null, eig, margin)


def covariance_history(model: EstimatorModel | KalmanDesign, n_steps: int,
                       P0: np.ndarray | None = None, every: int = 1) -> np.ndarray:
    """Error-covariance diagonal of the time-varying Kalman filter, step by step.

    The filter recursion itself (predict ``A P A^T + G Qw G^T``, update in Joseph form), not
    a steady-state solver: it shows how the uncertainty of each state evolves from ``P0``,
    e.g. the linear growth of the absolute level with a random-walk road.

    Parameters
    ----------
    model : EstimatorModel or KalmanDesign
    n_steps : int
        Steps to run (> 0).
    P0 : (9, 9) array_like, optional
        Initial covariance [SI^2]; default 0 (state known exactly at k = 0).
    every : int
        Keep every ``every``-th step.

    Returns
    -------
    (ceil(n_steps / every), 9) ndarray
        A-posteriori variances [SI^2].
    """
    if int(n_steps) != n_steps or n_steps <= 0:
        raise EstimatorError(f"n_steps must be an integer > 0, got {n_steps!r}")
    A, C, R = model.A, model.C, model.R
    GQG = model.G @ model.Qw @ model.G.T
    n = A.shape[0]
    P = np.zeros((n, n)) if P0 is None else np.array(P0, dtype=float)
    I = np.eye(n)
    out = []
    for k in range(int(n_steps)):
        P = A @ P @ A.T + GQG
        S = C @ P @ C.T + R
        Kk = np.linalg.solve(S, C @ P).T
        IKC = I - Kk @ C
        P = IKC @ P @ IKC.T + Kk @ R @ Kk.T
        if k % every == 0:
            out.append(np.diag(P).copy())
    return np.array(out)


# ------------------------------------------------------------------ relative coordinates, LQG

#: Names of the relative coordinates (all observable from the seat kit).
RELATIVE_NAMES = ("z1-z2", "z1dot", "z2-z3", "z2dot", "z3-zeta", "z3dot", "Fa")


def relative_coordinates() -> np.ndarray:
    """T : (7, 9) map from the estimator state to the relative coordinates.

    ``r = T [x; zeta; Fd] = [z1-z2, z1dot, z2-z3, z2dot, z3-zeta, z3dot, Fa]``: seat stroke,
    absolute seat velocity, bus suspension deflection, body velocity, tyre deflection, wheel
    velocity, actuator force (Fd is not a coordinate of the plant: column of zeros).
    T annihilates the common level (1, 0, 1, 0, 1, 0, 0, 1, 0).
    """
    T = np.zeros((N_STATES, N_EST))
    T[0, Z1], T[0, Z2] = 1.0, -1.0
    T[1, Z1D] = 1.0
    T[2, Z2], T[2, Z3] = 1.0, -1.0
    T[3, Z2D] = 1.0
    T[4, Z3], T[4, ZETA] = 1.0, -1.0
    T[5, Z3D] = 1.0
    T[6, FA] = 1.0
    return T


def relative_model(params: BusSeatParams = TABLE1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous model on the relative coordinates: ``r_dot = Ar r + Br u + Gr zeta_dot``.

    Derived from :func:`seat_sim.model.continuous_model` by projection with
    :func:`relative_coordinates` (exact: the common level is an invariant null direction).

    Returns
    -------
    Ar : (7, 7) [1/s]; Br : (7, 1) [per unit command]; Gr : (7, 1) road velocity in [-].
    """
    ss = continuous_model(params)
    Aa = np.zeros((N_STATES + 1, N_STATES + 1))        # [x; zeta], zeta_dot as the input
    Aa[:N_STATES, :N_STATES] = ss.A
    Aa[:N_STATES, ZETA] = ss.H[:, 0]
    T = relative_coordinates()[:, :N_STATES + 1]
    Tp = np.linalg.pinv(T)
    Ar = T @ Aa @ Tp
    if np.max(np.abs(T @ Aa - Ar @ T)) > 1e-9 * np.max(np.abs(Aa)):
        raise EstimatorError("internal: the plant is not invariant to the common level")
    Br = T[:, :N_STATES] @ ss.B
    Gr = np.zeros((N_STATES, 1))
    Gr[4, 0] = -1.0                     # d(z3 - zeta)/dt = z3dot - zeta_dot
    Ar[np.abs(Ar) < 1e-12 * np.max(np.abs(Ar))] = 0.0
    return Ar, Br, Gr


#: Bryson weights of the LQG variant: the paper's numbers on (stroke, z1dot, z1ddot), with the
#: displacement bound 0.05 m read as the stroke bound.
LQG_WEIGHTS = PAPER_WEIGHTS


@dataclass(frozen=True, eq=False)
class LQGDesign:
    """LQR on measurable outputs, designed on the relative coordinates (:func:`design_lqg`).

    K_rel : (7,) gain on r [per unit of each relative coordinate], ``u = -K_rel r``;
    K_est : (9,) the same law on the estimator state (``K_rel T``; its common-level component
    is zero, so the law never needs an absolute position); S : (7, 7) ARE solution;
    poles : (7,) closed-loop poles [rad/s]; Q : (7, 7), R : (1, 1) weights;
    output_names : the weighted outputs.
    """

    K_rel: np.ndarray
    K_est: np.ndarray
    S: np.ndarray
    poles: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    weights: BrysonWeights
    params: BusSeatParams
    output_names: tuple[str, ...] = ("stroke z1-z2", "z1dot", "z1ddot")


def design_lqg(params: BusSeatParams = TABLE1, weights: BrysonWeights = LQG_WEIGHTS
               ) -> LQGDesign:
    """LQR (python-control ``lqr``) weighting only measurable outputs, by Bryson's rule.

    Outputs ``[z1 - z2, z1dot, z1ddot]`` (stroke [m], absolute seat velocity [m/s], seat
    acceleration [m/s^2]) weighted ``diag(alpha_i^2 / y_i,max^2)`` as in eq. (18), command
    weight ``delta^2 / u_max^2``; state ``r`` of :func:`relative_model`. With the Kalman
    filter of :func:`design_kalman` this is the LQG controller.
    """
    import control

    Ar, Br, _ = relative_model(params)
    ss = continuous_model(params)
    T = relative_coordinates()
    Tp = np.linalg.pinv(T[:, :N_STATES + 1])
    c_acc = np.r_[ss.A[Z1D], 0.0] @ Tp              # z1ddot on r
    Cy = np.zeros((3, N_STATES))
    Cy[0, 0] = 1.0
    Cy[1, 1] = 1.0
    Cy[2] = c_acc
    Cy[np.abs(Cy) < 1e-12 * np.max(np.abs(Cy))] = 0.0
    Q = Cy.T @ weights.Qy @ Cy
    Q = 0.5 * (Q + Q.T)
    R = weights.Qu
    K, S, E = control.lqr(Ar, Br, Q, R)
    K = np.asarray(K, dtype=float).reshape(-1)
    if not np.all(np.isfinite(K)):
        raise EstimatorError("LQG design produced a non-finite gain; check the weights")
    K_est = K @ T
    return LQGDesign(K, np.ascontiguousarray(K_est), np.asarray(S), np.asarray(E), Q, R,
                     weights, params)


def gain_on_estimate(K, n: int = N_EST) -> np.ndarray:
    """A feedback gain as an (n,) array on the estimator state.

    ``K`` may be a (7,) plant-state gain (e.g. ``StateFeedback.K`` of the paper's LQR), a (9,)
    gain on the physical estimator states (e.g. :attr:`LQGDesign.K_est`), an (n,) gain, an
    :class:`LQGDesign`, or any object with a ``K`` attribute (its ``K_estimate`` instead, if
    it has one: the ``lqg`` law). Missing entries (road, Fd, biases) get gain 0.
    """
    if isinstance(K, LQGDesign):
        K = K.K_est
    elif getattr(K, "K_estimate", None) is not None:    # a law's own gain on the estimate
        K = K.K_estimate
    elif hasattr(K, "K"):
        K = K.K
    Kv = np.asarray(K, dtype=float).reshape(-1)
    sizes = sorted({N_STATES, N_EST, n})
    if Kv.size in (N_STATES, N_EST) and n > Kv.size:
        Kv = np.r_[Kv, np.zeros(n - Kv.size)]
    if Kv.size != n:
        raise EstimatorError(f"gain K must have {' or '.join(str(k) for k in sizes if k <= n)} "
                             f"values, got {Kv.size}")
    if not np.all(np.isfinite(Kv)):
        raise EstimatorError(f"gain K must be finite, got {Kv.tolist()}")
    return np.ascontiguousarray(Kv)


# ------------------------------------------------------------------ the compiled filter

@njit(cache=True)
def kf_update(C, M, x_pred, y, x_filt):
    """Measurement update ``x_filt = x_pred + M (y - C x_pred)``, allocation-free.

    C : (m, n); M : (n, m); x_pred : (n,) a-priori estimate; y : (m,) measurement [SI];
    x_filt : (n,) output, must not alias ``x_pred``.
    """
    n = x_pred.shape[0]
    m = y.shape[0]
    if (C.shape[0] != m or C.shape[1] != n or M.shape[0] != n or M.shape[1] != m
            or x_filt.shape[0] != n):
        raise EstimatorError("kf_update: shapes must be C (m, n), M (n, m), x_pred (n,), "
                             "y (m,), x_filt (n,)")
    for j in range(n):
        x_filt[j] = x_pred[j]
    for i in range(m):
        e = y[i]
        for j in range(n):
            e -= C[i, j] * x_pred[j]
        for j in range(n):
            x_filt[j] += M[j, i] * e


@njit(cache=True)
def kf_predict(A, B, x_filt, u, x_pred):
    """Time update ``x_pred = A x_filt + B u`` (u the command actually applied), in place.

    A : (n, n); B : (n,); x_filt : (n,); u : float [-]; x_pred : (n,) output (not ``x_filt``).
    """
    n = x_filt.shape[0]
    if A.shape[0] != n or A.shape[1] != n or B.shape[0] != n or x_pred.shape[0] != n:
        raise EstimatorError("kf_predict: shapes must be A (n, n), B (n,), x_filt (n,), "
                             "x_pred (n,)")
    for i in range(n):
        acc = B[i] * u
        for j in range(n):
            acc += A[i, j] * x_filt[j]
        x_pred[i] = acc


@njit(cache=True)
def kf_step(A, B, C, M, K, x_pred, y, x_filt, stroke_limit_m=0.05, stroke_taper=0.8):
    """One control tick: update with ``y``, command ``u = guard(sat(-K x_filt))``, predict.
    Returns u.

    Parameters
    ----------
    A : (n, n), B : (n,), C : (m, n), M : (n, m) float64 C-contiguous
        :class:`KalmanDesign` arrays.
    K : (n,) float64
        Gain on the estimate (:func:`gain_on_estimate`); zeros = estimate only (u = 0).
    x_pred : (n,) float64, in/out
        In: x_hat[k|k-1]. Out: x_hat[k+1|k].
    y : (m,) float64
        Measurement at step k, order and units of ``SensorSpec.sensors``.
    x_filt : (n,) float64, out
        x_hat[k|k] (the estimate the command was computed from).
    stroke_limit_m, stroke_taper : float
        The stroke guard of the full-state law (:func:`seat_control.controllers.stroke_guard`)
        on the estimated stroke x_hat[0] - x_hat[2] [m]; ``stroke_limit_m`` 0 = off.

    Returns
    -------
    float
        Normalised command u[k] in [-1, 1] (NaN estimate gives 0, fail-passive).

    Raises
    ------
    EstimatorError
        Inconsistent array shapes (checked every call: a few ns, and numba would otherwise
        write out of bounds).
    """
    if K.shape[0] != x_pred.shape[0]:
        raise EstimatorError("kf_step: K must have one gain per estimator state (n,)")
    kf_update(C, M, x_pred, y, x_filt)
    u = feedback_command(K, x_filt, stroke_limit_m, stroke_taper)
    kf_predict(A, B, x_filt, u, x_pred)
    return u


@njit(cache=True)
def kf_step_level(A, B, C, M, K, Af, Bf, s, xc, x_pred, y, x_filt, stroke_limit_m=0.05,
                  stroke_taper=0.8):
    """:func:`kf_step` with the law on the estimate relative to the tracked road level:
    ``u = guard(sat(-K xc))``, ``xc`` (n,) the estimate relative to the level filter
    ``(Af, Bf, s)`` (:func:`seat_control.level.level_relative`, which it steps). Returns u."""
    if K.shape[0] != x_pred.shape[0] or xc.shape[0] != x_pred.shape[0]:
        raise EstimatorError("kf_step_level: K and xc must have one entry per estimator "
                             "state (n,)")
    kf_update(C, M, x_pred, y, x_filt)
    u = level_feedback(K, Af, Bf, s, x_filt, xc, stroke_limit_m, stroke_taper)
    kf_predict(A, B, x_filt, u, x_pred)
    return u


@njit(cache=True)
def run_filter(A, B, C, M, Y, U, x_pred0, X_filt):
    """Filter a record: Y (N, m) measurements, U (N,) applied commands -> X_filt (N, n)."""
    x_pred = x_pred0.copy()
    x_filt = np.empty_like(x_pred)
    for k in range(Y.shape[0]):
        kf_update(C, M, x_pred, Y[k], x_filt)
        X_filt[k, :] = x_filt
        kf_predict(A, B, x_filt, U[k], x_pred)


def filter_record(design: KalmanDesign, y: np.ndarray, u: np.ndarray,
                  x_hat0: np.ndarray | None = None) -> np.ndarray:
    """Run the filter over recorded measurements (offline, e.g. a bag or a simulation).

    Parameters
    ----------
    design : KalmanDesign
    y : (N, m) array_like
        Measurements, order and units of ``design.sensors``.
    u : (N,) array_like
        Commands applied at each step [-].
    x_hat0 : (n,) array_like, optional
        Prior estimate x_hat[0|-1]; default at rest at level 0.

    Returns
    -------
    (N, n) ndarray
        Filtered estimates x_hat[k|k] [SI].
    """
    Y = np.ascontiguousarray(y, dtype=float)
    U = np.ascontiguousarray(u, dtype=float).reshape(-1)
    if Y.ndim != 2 or Y.shape[1] != design.n_outputs:
        raise EstimatorError(f"y must have shape (N, {design.n_outputs}) for sensors "
                             f"{design.sensors.sensors}, got {Y.shape}")
    if U.shape[0] != Y.shape[0]:
        raise EstimatorError(f"u must have {Y.shape[0]} samples (one per row of y), got "
                             f"{U.shape[0]}")
    x0 = (design.initial_estimate() if x_hat0 is None
          else np.ascontiguousarray(x_hat0, dtype=float))
    if x0.shape != (design.n_states,):
        raise EstimatorError(f"x_hat0 must have shape ({design.n_states},), got {x0.shape}")
    X = np.empty((Y.shape[0], design.n_states))
    run_filter(design.A, design.B, design.C, design.M, Y, U, x0, X)
    return X


def warm_up() -> None:
    """Compile (or load from cache) the filter kernels before entering a real-time loop."""
    n, m = N_EST, 3
    A = np.eye(n)
    b = np.zeros(n)
    C = np.zeros((m, n))
    M = np.zeros((n, m))
    xp = np.zeros(n)
    xf = np.zeros(n)
    kf_step(A, b, C, M, b, xp, np.zeros(m), xf)
    kf_step_level(A, b, C, M, b, np.zeros((2, 2)), np.zeros(2), np.array([0.0, 0.0, -1.0]),
                  np.zeros(n), xp, np.zeros(m), xf)
    run_filter(A, b, C, M, np.zeros((1, m)), np.zeros(1), xp, np.zeros((1, n)))

