# Protocol version 1 (no authentication) on the actuator link, for the v1/v2 cost comparison
# of docs/performance.md:  bench_node_cpu.py --cli -- --plant driver --params <this file>
seat_driver:
  ros__parameters:
    insecure_link: true
