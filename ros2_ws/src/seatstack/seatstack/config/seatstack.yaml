# Parameters of the seat stack's nodes, with units. Load with
#   seatstack run --params FILE      or      ros2 run <pkg> <exe> --ros-args --params-file FILE
# Every key must be declared by its node: a typo is an error, never silently ignored.
/**:
  ros__parameters:
    # Table 1 plant parameters (used by seat_sim to simulate and by lqr_controller to design)
    m1: 100.0        # kg, seat (20 kg) + driver (80 kg)
    m2: 4000.0       # kg, bus sprung mass (quarter)
    m3: 550.0        # kg, unsprung mass
    k1: 20000.0      # N/m, seat spring
    k2: 320000.0     # N/m, bus suspension spring
    k3: 1700000.0    # N/m, tyre radial stiffness
    c1: 1000.0       # N s/m, seat damper
    c2: 10000.0      # N s/m, bus damper
    ka: 650.0        # N per control unit, actuator gain
    Ta: 0.03         # s, actuator time constant

road_profile:
  ros__parameters:
    road_class: "B"          # paper's A-D (Table 3) or ISO-A..ISO-H
    seed: 0                  # random phases of eq. (24)
    speed_kmh: 100.0         # km/h
    n_harmonics: 1000        # harmonics of eq. (24)
    rate_hz: 1000.0          # Hz, must equal seat_sim rate_hz
    lead_s: 1.0              # s, how far ahead of real time the road is published

seat_sim:
  ros__parameters:
    rate_hz: 1000.0          # Hz, plant step rate
    command_timeout_s: 0.010 # s, no fresh command for this long -> u = 0 (fail-passive)
    accel_noise_std: 0.0     # m/s^2, accelerometer noise (off by default)
    accel_bias: 0.0          # m/s^2
    frame_id: "seat_link"

lqr_controller:
  ros__parameters:
    controller: "lqr"                # lqr | lqr-paper | mpc | pid | skyhook | lqg | passive
    y_max: [0.05, 0.5, 5.0]          # m, m/s, m/s^2 (Bryson, eq. 18)
    alpha: [0.4243, 0.4243, 0.8]     # eq. (20)
    delta: 1.0                       # eq. (21)
    skyhook_c: 2000.0                # N s/m
    state_timeout_s: 0.010           # s

comfort_monitor:
  ros__parameters:
    fs_hz: 1000.0            # Hz, accelerometer rate
    remove_gravity: true     # the IMU reports specific force (REP 145)
    publish_rate_hz: 10.0    # Hz, metric topics
    exposure_h: 8.0          # h, daily exposure for A(8)
