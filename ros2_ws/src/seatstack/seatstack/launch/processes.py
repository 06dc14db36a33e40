"""Start the graph's nodes as separate OS processes, watch them, and stop them all.

Each node runs as ``python -m <module> --ros-args --params-file <run params> [-r __ns:=..]``
in its own process group. Stopping sends SIGINT, waits, then SIGKILLs whatever is left, so no
process outlives the launcher. If the launcher itself dies without stopping them (SIGKILL, a
crash, the OOM killer), the kernel sends each of them SIGTERM (:func:`die_with_parent`), and
they shut down as on Ctrl-C. Discovery is localhost-only unless ``network`` is asked for.
"""
from __future__ import annotations

import ctypes
import functools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["NodeProcess", "ProcessLauncher", "die_with_parent", "graph_env",
           "fastdds_profile_file"]

_PR_SET_PDEATHSIG = 1     # <linux/prctl.h>


@functools.lru_cache(maxsize=1)
def _prctl():
    """libc's ``prctl``, resolved once in the launcher (never in a forked child), or None
    where there is none (not Linux)."""
    try:
        f = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    f.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    f.restype = ctypes.c_int
    return f


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """A ``preexec_fn`` for :class:`subprocess.Popen`: the child gets ``sig`` when the process
    that started it dies, however it dies (SIGKILL included), via ``prctl(PR_SET_PDEATHSIG)``.
    None where prctl does not exist. Used for every process of the graph (the nodes and the
    hardware emulator), together with ``start_new_session=True`` (the kernel's parent-death
    signal does not depend on the session or the process group).

    SIGTERM, not SIGKILL: every node handles SIGTERM like Ctrl-C (``run_nodes``, the
    recorder's ``main``): the recorder drains its queues and closes its bag, the comfort
    monitor closes its own, the actuator driver sends the device a passive command (u = 0)
    and drops ``HOST_READY``, the simulator and the emulator stop stepping. A SIGKILL would
    leave both bags to ``seatstack bag recover`` and the device to its watchdog. The price:
    a node hung so badly that it ignores SIGTERM is not killed (docs/safety.md, "When the
    launcher dies").

    What the function runs in the child, between fork and exec, is kept minimal (no import,
    no allocation of note, no lock; ``prctl`` was resolved in the parent):

    1. ``sig`` back to its default action. The launcher handles SIGTERM in Python, and the
       child inherits that handler until exec; a death signal caught by it would be lost at
       exec and the child would run on, orphaned. With the default action it terminates the
       child at any point up to the node installing its own handler.
    2. ``prctl(PR_SET_PDEATHSIG, sig)``; it is kept across exec (not for set-user-ID
       programs, which these are not).
    3. The race: if the parent died before step 2, no signal will ever come; the parent pid
       has then changed (the child was re-parented), and the child exits at once.

    The signal fires when the *thread* that forked the child ends, not only the process: call
    Popen from a thread that lives as long as the launcher (``seatstack run`` starts everything
    from its main thread). It can also come more than once: a child whose parent thread ends
    while other threads of the launcher still live is re-parented to one of them and signalled
    again when that one ends (measured: 1-4 SIGTERMs with a 5-thread parent; the launcher has
    at least 3, BLAS included). A node must therefore not let a repeated SIGTERM interrupt
    its shutdown.
    """
    prctl = _prctl()
    if prctl is None:
        return None
    parent = os.getpid()

    def preexec() -> None:
        signal.signal(sig, signal.SIG_DFL)
        if prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        if os.getppid() != parent:
            os._exit(128 + int(sig))   # the launcher is already gone

    return preexec

#: Fast DDS participant profiles of the graph's processes (docs/safety.md).
#:
#: Both: a participant that stops announcing itself (a SIGKILLed node) is dropped from
#: discovery after leaseDuration, 2 s instead of Fast DDS's default 20 s. Without it the plant
#: counts a killed controller's publisher for 20 s, sees two publishers once the controller
#: is restarted, and stays passive that long.
#:
#: Localhost (the default): UDP only on 127.0.0.1, plus shared memory. ROS_AUTOMATIC_
#: DISCOVERY_RANGE=LOCALHOST alone stops the graph from *looking* beyond this machine, but its
#: participants still listen on every interface: a participant elsewhere that knows the
#: address (ROS_STATIC_PEERS=<this host>) could discover, read and command the graph
#: (tests/test_netns.py shows both). Used unless the user sets FASTRTPS/FASTDDS_DEFAULT_
#: PROFILES_FILE. Under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps (Jazzy) also
#: adds a shared-memory transport to a profile that has none (measured 2026-12-23: a UDP-only
#: variant of this profile still got ``dds.shm`` threads), so no node of the graph can be
#: kept off shared memory this way.
#:
#: Both: reliable writers send a heartbeat every 100 ms instead of Fast DDS's default 3 s. With
#: 3 s, each reliable 1 kHz writer's heartbeat/ACKNACK round covered 3000 samples at once and
#: held the writer for long enough that, about once a second across the graph's writers, the
#: controller left a state unanswered; 100 ms spreads that work thinly (docs/performance.md:
#: missed steps 93 -> 12 per 60 000 with --rt).
_WRITER = """    <data_writer profile_name="seatstack_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>"""
#: Lockstep (``seatstack run --lockstep``): a heartbeat every 10 ms, answered at once. The
#: plant waits every 250 steps until its reliable readers have acknowledged all it sent
#: (seat_common.node.flush_publishers), and an acknowledgement only answers a heartbeat: with
#: 100 ms that wait took 78 ms (median: the last of five writers' heartbeats, plus the reader's
#: 5 ms response delay), as long as the 250 steps themselves at 3x real time; with this, 10 ms.
_WRITER_LOCKSTEP = """    <data_writer profile_name="seatstack_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><nanosec>10000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
    <data_reader profile_name="seatstack_reader" is_default_profile="true">
      <times>
        <heartbeatResponseDelay><nanosec>0</nanosec></heartbeatResponseDelay>
      </times>
    </data_reader>"""
_LEASE = """        <builtin>
          <discovery_config>
            <leaseDuration><sec>2</sec></leaseDuration>
            <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>"""
_FASTDDS_PROFILES = {
    "network": f"""<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="seatstack_network" is_default_profile="true">
      <rtps>
{_LEASE}
      </rtps>
    </participant>
{_WRITER}
  </profiles>
</dds>
""",
    "localhost": f"""<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>seatstack_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>seatstack_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="seatstack_localhost" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>seatstack_udp_localhost</transport_id>
          <transport_id>seatstack_shm</transport_id>
        </userTransports>
{_LEASE}
      </rtps>
    </participant>
{_WRITER}
  </profiles>
</dds>
""",
}


def fastdds_profile_file(network: bool = False, lockstep: bool = False) -> Path:
    """The graph's Fast DDS profile (see :data:`_FASTDDS_PROFILES`; ``lockstep``: with
    :data:`_WRITER_LOCKSTEP`), written once to a temporary file named by its content."""
    import hashlib
    import tempfile
    text = _FASTDDS_PROFILES["network" if network else "localhost"]
    if lockstep:
        text = text.replace(_WRITER, _WRITER_LOCKSTEP)
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"seatstack_fastdds_{digest}.xml"
    if not path.exists():
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def graph_env(network: bool = False, domain_id: int | None = None,
              lockstep: bool = False) -> dict[str, str]:
    """Environment for the nodes: localhost-only discovery by default (see docs/safety.md);
    ``lockstep``: the profile's lockstep variant. A profile of the user's own is kept (this
    project's real-time one, as the tests set it, is replaced by its lockstep variant)."""
    env = dict(os.environ)
    own = env.get("FASTRTPS_DEFAULT_PROFILES_FILE") or env.get("FASTDDS_DEFAULT_PROFILES_FILE")
    if not own or (lockstep and own == str(fastdds_profile_file(network))):
        env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile_file(network, lockstep))
    if network:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    else:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class NodeProcess:
    name: str
    popen: subprocess.Popen
    log_path: Path
    started_s: float = field(default_factory=time.monotonic)

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def last_error(self) -> str:
        """The last ``ERROR:`` line of the node's log (or its last line)."""
        try:
            lines = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        for line in reversed(lines):
            if line.startswith("ERROR:"):
                return line[len("ERROR:"):].strip()
        return lines[-1] if lines else ""


class ProcessLauncher:
    """Owns the node processes of one run."""

    def __init__(self, params_file: Path, log_dir: Path, namespace: str = "",
                 env: dict[str, str] | None = None) -> None:
        self.params_file = params_file
        self.log_dir = log_dir
        self.namespace = namespace
        self.env = env or graph_env()
        self.procs: list[NodeProcess] = []

    def start(self, name: str, module: str, extra_args: list[str] | None = None) -> NodeProcess:
        args = [sys.executable, "-m", module, "--ros-args", "--params-file",
                str(self.params_file)]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
        args += extra_args or []
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "w")
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                             start_new_session=True, preexec_fn=die_with_parent())
        log.close()
        proc = NodeProcess(name, p, log_path)
        self.procs.append(proc)
        return proc

    def get(self, name: str) -> NodeProcess:
        return next(p for p in self.procs if p.name == name)

    def failed(self) -> list[NodeProcess]:
        """Processes that exited with a non-zero code."""
        return [p for p in self.procs if not p.alive and p.popen.returncode not in (0, None)]

    def stop(self, names: list[str] | None = None, timeout_s: float = 2.0) -> None:
        """SIGINT the named (default: all) processes, wait ``timeout_s``, then SIGKILL."""
        targets = [p for p in self.procs if names is None or p.name in names]
        for p in targets:
            if p.alive:
                try:
                    os.killpg(p.popen.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for p in targets:
            try:
                p.popen.wait(max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in targets:
            if p.alive:
                try:
                    os.killpg(p.popen.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.popen.wait(2.0)
            else:
                # the group may hold stray children; make sure nothing survives
                try:
                    os.killpg(p.popen.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
