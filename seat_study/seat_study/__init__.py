"""The offline side of the seat stack (no ROS): the offline engine (:mod:`.engine`), the
paper's study (:mod:`.runner`, figures 3 to 14), the controller comparison (:mod:`.compare`),
the Monte Carlo study (:mod:`.montecarlo_run`), the road-level (:mod:`.level`) and
estimation (:mod:`.estimation`) studies, and the job backend (:mod:`.parallel`)."""

# Nothing is imported here: the CLI imports seat_study.errors, and the engine's kernels take
# seconds to load; import the module you need (seat_study.runner, seat_study.engine, ...).
