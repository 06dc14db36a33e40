"""Who can reach the graph: a participant in another network namespace on this machine.

Two namespaces are built for the test and joined by a veth pair with a private /30
(10.213.x.0/30): the graph runs in one (``ip netns exec``), an outsider (tests/inject.py
``outsider``: lists the topics it discovers, counts /seat/state samples, publishes a command
every 10 ms) in the other. All traffic stays on the veth pair: each namespace has only its
loopback and its end of the pair (multicast routed onto it). Everything is removed in the
fixture's finalizer, also when a test fails.

* default ``seatstack run`` (localhost only): two outsiders at once, one with multicast
  discovery and one that knows the graph's address (ROS_STATIC_PEERS), see nothing and
  command nothing;
* ``seatstack run --network --domain-id N``: it sees the graph, reads the plant's state, and
  its commands reach the plant, which refuses them (not its pinned controller's) and names
  it in an ERROR.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from inject import OUTSIDER_U  # noqa: E402

pytestmark = pytest.mark.ros

INJECT = str(Path(__file__).with_name("inject.py"))
GRAPH_ONLY = {"/seat/imu", "/bus/tyre_force", "/road/profile", "/diagnostics",
              "/comfort/aw_rms"}


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def _netns_available() -> str:
    if os.geteuid() != 0:
        return "needs root for ip netns"
    if shutil.which("ip") is None:
        return "no ip command"
    probe = f"ssprobe{os.getpid() % 100000}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns does not work here: {r.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return ""


@pytest.fixture(scope="module")
def netns():
    why = _netns_available()
    if why:
        pytest.skip(why)
    tag = os.getpid() % 100000
    g, o = f"ssg{tag}", f"sso{tag}"
    a, b = f"ssa{tag}", f"ssb{tag}"
    net = 10 + os.getpid() % 240
    ga, oa = f"10.213.{net}.1", f"10.213.{net}.2"
    try:
        _ip("netns", "add", g)
        _ip("netns", "add", o)
        _ip("link", "add", a, "type", "veth", "peer", "name", b)
        _ip("link", "set", a, "netns", g)
        _ip("link", "set", b, "netns", o)
        for ns, dev, addr in ((g, a, ga), (o, b, oa)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            # DDS discovery multicast goes onto the pair (the namespace has no other link)
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)
        yield {"graph": g, "outsider": o, "graph_ip": ga, "outsider_ip": oa}
    finally:
        for ns in (g, o):
            pids = _ip("netns", "pids", ns, check=False).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", ns, check=False)
        _ip("link", "del", a, check=False)         # gone with its namespace; just in case
        assert g not in _ip("netns", "list", check=False).stdout


#: the drive [s] and how long each outsider listens and publishes [s] (it starts once the
#: plant is ready, so it ends inside the drive). An outsider that must be kept out listens
#: for a fixed window; one that may come in (--network) stays until discovery has matched it
#: and 50 of its commands went out after that, with the window only as a limit: on a loaded
#: machine discovery took longer than a fixed 7 s window once, and the test failed.
DRIVE_S, OUTSIDER_S = 10, 7
NETWORK_DRIVE_S, NETWORK_OUTSIDER_S, AFTER_MATCH = 30, 27, 50


def _case(netns: dict, run_dir: Path, run_args: list[str],
          outsiders: dict[str, dict], drive_s: float = DRIVE_S,
          outsider_args: tuple[str, ...] = ("--seconds", str(OUTSIDER_S))) -> dict[str, dict]:
    """One drive in the graph's namespace with the outsiders ``{name: extra env}`` beside
    it, at once, in theirs. Returns per outsider what it saw and what the plant did."""
    env = dict(os.environ)
    # the launcher picks the Fast DDS profile from --network (conftest sets the localhost
    # one for the nodes tests start by hand; a user's own profile would win)
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    launcher = subprocess.Popen(
        ["ip", "netns", "exec", netns["graph"], "nice", "-n", "-10", sys.executable, "-m",
         "seatstack.cli", "run", "--quiet", "--no-offline", "--bag", str(run_dir),
         "--duration", str(drive_s), *run_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True)
    outs: dict[str, Path] = {}
    try:
        log = run_dir / "logs" / "seat_sim.log"
        deadline = time.monotonic() + 120
        while not (log.exists() and "plant ready" in log.read_text()):
            assert launcher.poll() is None, launcher.communicate()[1]
            assert time.monotonic() < deadline, "the graph did not start"
            time.sleep(0.2)
        procs = []
        for name, extra in outsiders.items():
            outs[name] = run_dir.parent / f"{run_dir.name}_{name}_outsider.json"
            oenv = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", **extra)
            oenv.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
            procs.append(subprocess.Popen(
                ["ip", "netns", "exec", netns["outsider"], sys.executable, INJECT,
                 "outsider", "--out", str(outs[name]), *outsider_args],
                env=oenv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        for p in procs:
            _out, err = p.communicate(timeout=120)
            assert p.returncode == 0, err
        _stdout, stderr = launcher.communicate(timeout=180)
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGINT)
            launcher.wait(30)
    assert launcher.returncode == 0, stderr
    from seat_analysis.extract import load_run
    run = load_run(run_dir)
    sim = run.last_diagnostic("seat_sim")["values"]
    errors = [st["message"] for _t, st in run.diagnostics
              if st["name"].endswith("seat_sim") and st["level"] == 2
              and "foreign publisher on" in st["message"]]
    common = {"sim": sim, "conflicts": errors,
              "outsider_cmds": int((np.abs(run.u - OUTSIDER_U) < 1e-12).sum())}
    return {name: {"outsider": json.loads(path.read_text()), **common}
            for name, path in outs.items()}


@pytest.fixture(scope="module")
def cases(netns, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("netns")
    domain = os.environ["ROS_DOMAIN_ID"]
    peers = {"ROS_STATIC_PEERS": netns["graph_ip"]}
    # one default drive for both outsiders (multicast discovery, and the graph's address
    # given): neither may see or command it; then a --network drive
    return {**_case(netns, tmp / "default", [], {"default": {}, "default_peers": peers}),
            **_case(netns, tmp / "network", ["--network", "--domain-id", domain],
                    {"network": {}}, NETWORK_DRIVE_S,
                    ("--seconds", str(NETWORK_OUTSIDER_S), "--until-matched",
                     str(AFTER_MATCH)))}


@pytest.mark.parametrize("name", ["default", "default_peers"])
def test_by_default_another_namespace_cannot_see_or_command_the_graph(cases, name):
    c = cases[name]
    o = c["outsider"]
    assert not GRAPH_ONLY & set(o["topics"]), o["topics"]
    # (how many commands it sent in its window depends on its scheduling: at least one)
    assert o["states"] == 0 and o["command_readers"] == 0 and o["published"] >= 1
    assert c["outsider_cmds"] == 0 and c["conflicts"] == []
    assert int(c["sim"]["cmd_conflicts"]) == 0


def test_with_network_another_namespace_sees_and_reaches_the_graph(cases):
    c = cases["network"]
    o = c["outsider"]
    assert GRAPH_ONLY <= set(o["topics"]), o["topics"]
    # how many states it got and how many of its commands reached the bag depend on how soon
    # discovery matched it on a loaded machine (printed below): at least one of each
    assert o["states"] >= 1 and o["command_readers"] == 2      # the plant and the recorder
    # its commands reached the plant (and the bag); the plant, pinned to its controller,
    # refused every one of them (foreign_publisher) and named the outsider in an ERROR,
    # without going passive
    assert c["outsider_cmds"] >= 1
    # (the ERROR names the second publisher's node once discovery has told the plant its
    # name: until then it reads _NODE_NAME_UNKNOWN_, which depends on the timing)
    assert c["conflicts"] and all("foreign publisher on seat/actuator_cmd" in m
                                  and "/lqr_controller" in m for m in c["conflicts"])
    named = any("outsider" in m for m in c["conflicts"])
    print(f"\nthe plant's conflict ERROR {'names' if named else 'does not yet name'} the "
          "outsider's node")
    assert int(c["sim"]["cmd_conflicts"]) >= 1 and int(c["sim"]["conflict_steps"]) == 0
    assert int(c["sim"]["foreign_publisher"]) >= 1
    print(f"\n--network: the outsider got {o['states']} states (first after "
          f"{o['first_state_s']} s), {c['outsider_cmds']} of its {o['published']} commands "
          f"are in the bag; the plant refused {c['sim']['foreign_publisher']}")
