"""The fleet's processes as the operating system sees them, through the `phalanx fleet` command.

Ctrl-C and SIGTERM end a run with one line, exit code 128 + the signal and a result.nc of the
samples so far (status "failed"), and every robot process ends with it; SIGKILL of the
command leaves no robot behind either (each dies with its parent, PR_SET_PDEATHSIG); a robot
whose key file is missing refuses to start, and so does the run (exit 2, one line, no process
left); and every socket the run's processes hold is on loopback. Each fleet start here is
five robot processes (about 15 s on two cores, then 10 ms per event: a 60 s run is still
stepping when the signal comes). Linux only: the tests read /proc.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _proc import Process, alive, descendants, naming

import phalanx as px

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux's /proc"),
]

PHALANX = str(Path(sys.executable).with_name("phalanx"))  # the installed console script
ENV = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1"}
ROBOTS = 5  # paper-sine's
T_FINAL = 60.0
LONG = ("--set", f"sim.t_final={T_FINAL:g}", "--set", "sim.control_rate=100", "--quiet")
STEPPING = 3.0  # [s] after every robot has compiled: the run is stepping
GONE_WITHIN = 5.0  # [s] for the processes of a run to end after the command did


def _assert_all_gone(processes: set[Process], keys: Path) -> None:
    """Within GONE_WITHIN s none of `processes` runs, nor any process started with `keys`."""
    deadline = time.monotonic() + GONE_WITHIN
    while (left := alive(processes) | naming(str(keys))) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, {pid: _cmdline(pid) for pid, _ in left}


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "(gone)"


def _address(hex_address: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """A /proc/net/{tcp,udp}[6] address: 32-bit words in the host's byte order."""
    raw = bytes.fromhex(hex_address)
    words = b"".join(raw[i : i + 4][:: -1 if sys.byteorder == "little" else 1]
                     for i in range(0, len(raw), 4))  # fmt: skip
    address = ipaddress.ip_address(words)
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        return address.ipv4_mapped
    return address


def _inet_sockets(pid: int) -> dict[int, tuple[str, str, int, str, str]]:
    """inode -> (table, local address, local port, remote address, state) of every TCP and
    UDP socket in `pid`'s network namespace."""
    out = {}
    for table in ("tcp", "tcp6", "udp", "udp6"):
        path = Path(f"/proc/{pid}/net/{table}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            f = line.split()
            (local, port), (remote, _), state, inode = f[1].split(":"), f[2].split(":"), f[3], f[9]
            out[int(inode)] = (table, str(_address(local)), int(port, 16),
                               str(_address(remote)), state)  # fmt: skip
    return out


def _socket_inodes(pid: int) -> set[int]:
    out = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            out.add(int(target[len("socket:[") : -1]))
    return out


def _assert_loopback_only(command: int, processes: set[Process]) -> None:
    """Every TCP or UDP socket of the command and its processes is on loopback, at both ends
    (a listening socket's remote end is the unspecified address); each robot listens (its
    inbox), and so does the orchestrator (the control plane)."""
    table = _inet_sockets(command)
    listening: dict[int, list[str]] = {}
    for pid in [command, *(p for p, _ in processes)]:
        for inode in _socket_inodes(pid) & set(table):
            kind, local, port, remote, state = table[inode]
            where = (pid, _cmdline(pid), kind, local, port, remote)
            assert ipaddress.ip_address(local).is_loopback, where
            remote_ip = ipaddress.ip_address(remote)
            assert remote_ip.is_loopback or remote_ip.is_unspecified, where
            if kind.startswith("tcp") and state == "0A":  # TCP_LISTEN
                listening.setdefault(pid, []).append(f"{local}:{port}")
    assert command in listening, listening
    robots = [p for p, _ in processes if "phalanx.fleet robot" in _cmdline(p)]
    assert len(robots) == ROBOTS, [_cmdline(p) for p, _ in processes]
    assert all(p in listening for p in robots), listening


# ------------------------------------------------------------------------------- runs
@pytest.fixture(scope="module")
def written_keys(tmp_path_factory) -> Path:
    """paper-sine's keys, as `phalanx keys` writes them."""
    folder = tmp_path_factory.mktemp("fleet-keys") / "keys"
    done = subprocess.run([PHALANX, "keys", str(folder), "--scenario", "paper-sine"],
                          capture_output=True, text=True, env=ENV, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return folder


@pytest.fixture
def keys(written_keys, tmp_path) -> Path:
    """A copy of the keys for this test alone: its path names this test's processes."""
    folder = tmp_path / "keys"
    shutil.copytree(written_keys, folder)  # modes kept: 700 and 600
    return folder


class Fleet:
    """`phalanx fleet paper-sine --out OUT --keys KEYS ...` started in the background."""

    def __init__(self, tmp_path: Path, keys: Path, *extra: str) -> None:
        self.out = tmp_path / "out"
        self.stdout, self.stderr = tmp_path / "stdout", tmp_path / "stderr"
        with self.stdout.open("wb") as out, self.stderr.open("wb") as err:
            self.proc = subprocess.Popen(
                [PHALANX, "fleet", "paper-sine", "--out", str(self.out), "--keys", str(keys),
                 *extra],
                stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=ENV,
            )  # fmt: skip

    def err(self) -> str:
        return self.stderr.read_text(errors="replace")

    def wait_stepping(self, wait: float = 180.0) -> None:
        """Until every robot has built and compiled its step, then STEPPING s more."""
        deadline = time.monotonic() + wait
        while True:
            logs = sorted((self.out / "logs").glob("robot-*.log"))
            ready = [p for p in logs if "built and compiled" in p.read_text(errors="replace")]
            if len(ready) == ROBOTS:
                break
            assert self.proc.poll() is None, ("ended before it stepped", self.err())
            assert time.monotonic() < deadline, ("no run within", wait, [p.name for p in ready])
            time.sleep(0.2)
        time.sleep(STEPPING)
        assert self.proc.poll() is None, ("ended before the signal", self.err())

    def wait(self, timeout: float = 120.0) -> int:
        return self.proc.wait(timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def fleet(tmp_path, keys):
    """A long fleet run (T_FINAL s of simulated time), killed at the end if still going."""
    run = Fleet(tmp_path, keys, *LONG)
    yield run
    run.kill()


# ------------------------------------------------------------------------------- tests
@pytest.mark.timeout(400)
@pytest.mark.parametrize(
    ("signum", "how"), [(signal.SIGINT, "Ctrl-C (SIGINT)"), (signal.SIGTERM, "SIGTERM")]
)
def test_a_signal_keeps_the_samples_and_ends_every_process(fleet, keys, signum, how):
    """Sent to the command while the run steps (what Ctrl-C on a terminal sends it: the
    robots are in sessions of their own and leave the interrupt to the orchestrator). The
    run's sockets, meanwhile, are on loopback only."""
    fleet.wait_stepping()
    children = descendants(fleet.proc.pid)
    assert len(children) == ROBOTS, [_cmdline(p) for p, _ in children]
    _assert_loopback_only(fleet.proc.pid, children)
    fleet.proc.send_signal(signum)
    code = fleet.wait()
    err = fleet.err()
    assert "Traceback" not in err, err
    assert code == 128 + signum, (code, err)
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"error: interrupted by {how}; "), err
    assert str(fleet.out / "result.nc") in lines[-1], err
    ds = px.open_result(fleet.out / "result.nc")
    assert ds.attrs["status"] == "failed", ds.attrs
    assert "interrupted by the user" in ds.attrs["failure"], ds.attrs
    assert 0.0 < float(ds.time[-1]) < T_FINAL
    assert ds.attrs["fleet_security"].startswith("HMAC-SHA256")
    _assert_all_gone(children, keys)


@pytest.mark.timeout(400)
def test_sigkill_of_the_command_leaves_no_robot_behind(fleet, keys):
    """SIGKILL gives the orchestrator no time to stop anything: each robot gets SIGTERM from
    the kernel when its parent ends (PR_SET_PDEATHSIG)."""
    fleet.wait_stepping()
    children = descendants(fleet.proc.pid)
    assert len(children) == ROBOTS, [_cmdline(p) for p, _ in children]
    fleet.proc.kill()
    assert fleet.wait() == -signal.SIGKILL
    _assert_all_gone(children, keys)


@pytest.mark.timeout(120)
def test_sigkill_while_the_robots_start_leaves_none_behind(fleet, keys):
    """The orchestrator killed the moment its robots exist, before their Python has started:
    each finds its parent changed when it sets up the parent-death signal, and ends."""
    deadline = time.monotonic() + 60.0
    children: set[Process] = set()
    while len(children) < ROBOTS and time.monotonic() < deadline:
        children = descendants(fleet.proc.pid)
        time.sleep(0.005)
    assert len(children) == ROBOTS
    fleet.proc.kill()
    assert fleet.wait() == -signal.SIGKILL
    _assert_all_gone(children, keys)


@pytest.mark.timeout(400)
def test_a_missing_key_file_stops_the_run_before_it_starts(tmp_path, keys):
    """The manifest lists link-1-3.key, which is gone: robots 1 and 3 refuse to start (they
    load the keys of their links before all else), and so does the run. Without
    sim.control_rate (paper-sine has none), the command gives the robots 100 Hz and says so."""
    (keys / "link-1-3.key").unlink()
    run = Fleet(tmp_path, keys, "--set", "sim.t_final=3", "-q")
    seen: set[Process] = set()
    try:
        deadline = time.monotonic() + 300
        while run.proc.poll() is None and time.monotonic() < deadline:
            seen |= descendants(run.proc.pid)
            time.sleep(0.1)
        code = run.wait(10)
    finally:
        run.kill()
    err = run.err()
    assert "Traceback" not in err, err
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: robot-1 refused") or lines[0].startswith(
        "error: robot-3 refused"
    ), err
    assert str(keys / "link-1-3.key") in lines[0] and "missing" in lines[0], err
    assert not (run.out / "result.nc").exists()
    assert "the robots' computers run at 100 Hz" in run.stdout.read_text(), run.stdout.read_text()
    assert len(seen) >= ROBOTS, [_cmdline(p) for p, _ in seen]  # it had started them
    _assert_all_gone(seen, keys)


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    ("extra", "says"),
    [
        ((), "give --keys FOLDER"),
        (("--mode", "warp"), "--mode 'warp': choose lockstep or realtime"),
        (("--attacker", "teleport"), "--attacker 'teleport': choose one of"),
    ],
    ids=["no-keys-nor-insecure", "mode", "attacker"],
)
def test_options_a_fleet_cannot_run_with(tmp_path, keys, extra, says):
    """Refused before any process starts (nor the output folder is made)."""
    args = [PHALANX, "fleet", "paper-sine", "--out", str(tmp_path / "out")]
    if extra:  # the only problem is the option
        args += ["--keys", str(keys), *extra]
    done = subprocess.run(args, capture_output=True, text=True, env=ENV, timeout=100)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], done.stderr
    assert not (tmp_path / "out" / "logs").exists()
