"""The offline side of the seat stack (no ROS): the offline engine (:mod:`.engine`), the
paper's study (:mod:`.runner`, figures 3 to 14), the controller comparison (:mod:`.compare`),
the Monte Carlo study (:mod:`.montecarlo_run`), the road-level (:mod:`.level`) and
estimation (:mod:`.estimation`) studies, and the job backend (:mod:`.parallel`)."""
from .runner import StudyConfig, StudyResult, run_study

__all__ = ["StudyConfig", "StudyResult", "run_study"]
