"""What every package of the seat stack shares.

* :mod:`.interfaces` -- the graph's contract as plain values: topic names, QoS, frames;
* :mod:`.paramspec` -- node parameter specifications and their validation (no rclpy);
* :mod:`.node` and :mod:`.polling` -- the rclpy plumbing every node uses (declaring
  parameters, diagnostics, the real-time profile, signal handling, polled subscriptions);
* :mod:`.bag` and :mod:`.cdr` -- the rosbag2-compatible MCAP layer (pure ``mcap``) and the
  CDR layouts of the graph's messages;
* :mod:`.csvtable` -- the one reader of numeric CSV tables (road profiles, accelerometer logs);
* :mod:`.loop` and :mod:`.messages` -- what the 1 kHz loops share (gc freeze, latency ring,
  the IMU message);
* :mod:`.lazy` -- first-use imports for package ``__init__``s (PEP 562).

Nothing here imports a sibling package; docs/architecture.md draws the layers.
"""
