"""The fleet's transport candidates, pyzmq and eclipse-zenoh, on this machine's loopback.

    python benchmarks/bench_transport.py [--seconds 20] [--rate 100] [--robots 5]
                                         [--transport zmq|zenoh|both]

One OS process per robot (multiprocessing, "spawn"), in the paper's tree: robot 0 leads 1 and 2,
robot 1 leads 3, robot 2 leads 4 (with more `--robots`, two chains: robot i > 2 follows i - 2).
Every robot runs a loop at `--rate` Hz on the wall clock: period k starts at start + k T (T = 1 /
rate, start common to all robots), the robot sleeps until then (time.sleep of what remains), its
lateness is when it woke minus when the period started, and a period that starts more than one
period late is a deadline miss. Periods are never skipped, so a leader sends exactly one message per
period to each of its followers: 120 bytes, a header (magic, source, destination, sequence number,
the send time from time.clock_gettime_ns(CLOCK_MONOTONIC), which is system-wide on Linux and so
comparable across processes), the leader's (theta, v, omega), padding, and an HMAC-SHA256 tag over
all of it. The follower takes the receive time first, then checks the tag and header (on the
receiving thread, so its CPU is counted but not in the latency); latency = receive - send, one way.
The first 2 s are a warm-up (connections, subscriptions); then `--seconds` are measured, and a
message of a measured period that never arrives (or arrives with a bad tag) is lost. For scale, the
parent first measures the machine's timer wake-up floor (the lateness of the same sleep loop in one
process, no messages), and during the window how busy the whole machine was (/proc/stat) beyond the
robots' own CPU: the machine may be shared, and a run where others were busy is not a measurement of
the transport.

Both transports are used the same way: the robot's main thread sleeps to the period starts and
sends; messages are received on another thread (zmq: a thread of ours blocked in zmq_poll with a
100 ms timeout; zenoh: its own callback thread), which stamps them on arrival. Nothing busy-waits.

- zmq: PUSH/PULL over tcp://127.0.0.1, one PUSH socket per leader->follower link, connected to a
  PULL socket the follower binds (its inbox). PUSH/PULL rather than PUB/SUB because every link
  carries its own message (its own HMAC key), point to point, so there is nothing to fan out or
  filter; PUB/SUB would add subscription propagation (the slow-joiner drop) and drop silently at
  its high-water mark, whereas a non-blocking PUSH send reports EAGAIN, so every message is
  either accounted as sent or counted as a send drop. IMMEDIATE = 1 (queue only on completed
  connections), LINGER = 0, small high-water marks (a control loop wants fresh data, not a
  backlog), TCP_NODELAY is libzmq's default.
- zenoh: a peer session per process, listening only on tcp/127.0.0.1:<port>, connecting only to
  its leader's endpoint, multicast scouting and gossip off (so nothing leaves the machine); one
  express (no batching) publisher per link, key phalanx/bench/<leader>/<follower>, DROP
  congestion control; the follower subscribes to its key with a callback.

Loopback only is a hard rule: before measuring, every socket of every robot process is listed
(psutil) and the run stops if any address is not 127.0.0.1 / ::1, or if any UDP socket exists.

CPU per robot: resource.getrusage(RUSAGE_SELF) in the robot process (all its threads, including
zenoh's) over the measured window, as a percentage of one core; and the process's whole-life CPU
(imports and session set-up included) read by psutil just before it exits. Every child is a
daemon, dies with its parent (PR_SET_PDEATHSIG), ignores Ctrl-C (the parent handles it) and is
joined, then terminated, then killed, on every way out.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import hmac
import importlib.metadata
import json
import multiprocessing as mp
import os
import platform
import queue
import resource
import signal
import socket
import struct
import sys
import threading
import time
import traceback

import numpy as np

WARMUP = 2.0  # [s] before the measured window
DRAIN = 0.5  # [s] after the last send, for the last messages to arrive
MSG_SIZE = 120  # [B]
MAGIC = b"PHLX"
HEADER = struct.Struct("<4sBBBBQqddd")  # magic, version, kind, src, dst, seq, send_ns, th, v, w
TAG_SIZE = 32  # HMAC-SHA256
PAD = bytes(MSG_SIZE - HEADER.size - TAG_SIZE)
READY_TIMEOUT = 60.0  # [s] for every robot to be set up (and zenoh peers connected)
LOOPBACK = {"127.0.0.1", "::1"}


def _now() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def leader_of(i: int) -> int | None:
    """The paper's tree: robot 0 leads 1 and 2, then two chains (1 -> 3 -> 5 ..., 2 -> 4 ...)."""
    return None if i == 0 else 0 if i <= 2 else i - 2


def followers_of(i: int, n: int) -> list[int]:
    return [j for j in range(1, n) if leader_of(j) == i]


def _key(src: int, dst: int) -> bytes:
    return hashlib.sha256(b"phalanx-bench-link-%d-%d" % (src, dst)).digest()


# --- the robot process -------------------------------------------------------------------------


class _Inbox:
    """What a follower received: stamped on arrival, then checked (tag, header), by sequence."""

    def __init__(self, src: int, dst: int):
        self.src, self.dst, self.key = src, dst, _key(src, dst)
        self.latency: dict[int, int] = {}  # sequence number -> receive ns - send ns
        self.bad = self.dup = 0
        self.lock = threading.Lock()

    def on_message(self, recv_ns: int, data: bytes) -> None:
        """Called on the receiving thread right after the receive stamp was taken."""
        body, tag = data[:-TAG_SIZE], data[-TAG_SIZE:]
        ok = len(data) == MSG_SIZE and hmac.compare_digest(
            hmac.digest(self.key, body, "sha256"), tag
        )
        if ok:
            magic, _, _, src, dst, seq, send_ns, *_ = HEADER.unpack_from(body)
            ok = magic == MAGIC and (src, dst) == (self.src, self.dst)
        with self.lock:
            if not ok:
                self.bad += 1
            elif seq in self.latency:
                self.dup += 1
            else:
                self.latency[seq] = recv_ns - send_ns

    def summary(self, first: int, last: int) -> dict:
        """Latencies [ns] of the measured periods first..last-1, and how many were lost."""
        with self.lock:
            lat = [self.latency[s] for s in range(first, last) if s in self.latency]
            return {
                "latency_ns": lat,
                "lost": (last - first) - len(lat),
                "bad": self.bad,
                "dup": self.dup,
            }


class _Zmq:
    def __init__(self, me: int, ports: list[int], n: int, inbox: _Inbox | None):
        import zmq

        self.zmq = zmq
        self.ctx = zmq.Context(io_threads=1)
        self.push = {}
        for f in followers_of(me, n):
            s = self.ctx.socket(zmq.PUSH)
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.IMMEDIATE, 1)
            s.setsockopt(zmq.SNDHWM, 16)
            s.connect(f"tcp://127.0.0.1:{ports[f]}")
            self.push[f] = s
        self.inbox, self.stop, self.thread = inbox, threading.Event(), None
        if inbox is not None:
            self.pull = self.ctx.socket(zmq.PULL)
            self.pull.setsockopt(zmq.LINGER, 0)
            self.pull.setsockopt(zmq.RCVHWM, 16)
            self.pull.bind(f"tcp://127.0.0.1:{ports[me]}")
            self.thread = threading.Thread(target=self._receive, daemon=True)
            self.thread.start()

    def _receive(self) -> None:
        zmq, pull, inbox = self.zmq, self.pull, self.inbox
        poller = zmq.Poller()
        poller.register(pull, zmq.POLLIN)
        while not self.stop.is_set():
            if not poller.poll(100):  # [ms] a timeout only to notice `stop`
                continue
            while True:
                try:
                    data = pull.recv(zmq.NOBLOCK, copy=True)
                except zmq.Again:
                    break
                inbox.on_message(_now(), data)

    def wait_connected(self, deadline: float) -> None:
        pass  # connect is asynchronous and retried every 100 ms; the warm-up covers it

    def send(self, dst: int, data: bytes) -> bool:
        try:
            self.push[dst].send(data, self.zmq.NOBLOCK, copy=True)
            return True
        except self.zmq.Again:
            return False

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join(1.0)
        self.ctx.destroy(linger=0)


class _Zenoh:
    def __init__(self, me: int, ports: list[int], n: int, inbox: _Inbox | None):
        import zenoh

        up = leader_of(me)
        config = {
            "mode": "peer",
            "listen": {"endpoints": [f"tcp/127.0.0.1:{ports[me]}"]},
            "connect": {"endpoints": [] if up is None else [f"tcp/127.0.0.1:{ports[up]}"]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        }
        self.degree = (up is not None) + len(followers_of(me, n))
        self.session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
        self.pub = {
            f: self.session.declare_publisher(
                f"phalanx/bench/{me}/{f}",
                congestion_control=zenoh.CongestionControl.DROP,
                express=True,
            )
            for f in followers_of(me, n)
        }
        self.sub = None
        if inbox is not None:
            on_message = inbox.on_message

            def callback(sample) -> None:
                recv_ns = _now()
                on_message(recv_ns, sample.payload.to_bytes())

            self.sub = self.session.declare_subscriber(f"phalanx/bench/{up}/{me}", callback)

    def wait_connected(self, deadline: float) -> None:
        """Until this robot is connected to its leader and its followers (zenoh retries a
        failed connect with a back-off that could otherwise outlast the warm-up)."""
        while len(list(self.session.info.peers_zid())) < self.degree:
            if time.monotonic() > deadline:
                raise TimeoutError("zenoh peers not connected")
            time.sleep(0.05)

    def send(self, dst: int, data: bytes) -> bool:
        self.pub[dst].put(data)
        return True

    def close(self) -> None:
        if self.sub is not None:
            self.sub.undeclare()
        for p in self.pub.values():
            p.undeclare()
        self.session.close()


def _die_with_parent() -> None:
    try:  # Linux: SIGKILL this process when its parent dies, however it dies
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def robot(spec: dict, results, go, start_ns, release) -> None:
    """One robot: set up, report ready, wait for the common start, run, report, wait, exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends us
    _die_with_parent()
    me, n, kind = spec["robot"], spec["robots"], spec["transport"]
    rate, seconds = spec["rate"], spec["seconds"]
    link = None
    try:
        up = leader_of(me)
        inbox = _Inbox(up, me) if up is not None else None
        link = (_Zmq if kind == "zmq" else _Zenoh)(me, spec["ports"], n, inbox)
        link.wait_connected(time.monotonic() + READY_TIMEOUT)
        results.put(("ready", me, os.getpid()))
        if not go.wait(READY_TIMEOUT):
            raise TimeoutError("no start signal")
        t0 = start_ns.value
        period = round(1e9 / rate)
        w, m = round(WARMUP * rate), round(seconds * rate)
        d = round(DRAIN * rate)
        followers = followers_of(me, n)
        keys = {f: _key(me, f) for f in followers}
        late_ns: list[int] = []
        send_drops = sent = 0
        cpu0 = cpu1 = 0.0
        theta = v = omega = 0.0
        for k in range(w + m + d):
            target = t0 + k * period
            now = _now()
            if now < target:
                time.sleep((target - now) * 1e-9)
                now = _now()
            if k == w:
                ru = resource.getrusage(resource.RUSAGE_SELF)
                cpu0 = ru.ru_utime + ru.ru_stime
            elif k == w + m:
                ru = resource.getrusage(resource.RUSAGE_SELF)
                cpu1 = ru.ru_utime + ru.ru_stime
            if w <= k < w + m:
                late_ns.append(now - target)
            if k >= w + m:
                continue  # the drain: followers keep receiving, nobody sends
            theta, v, omega = 0.1 * k / rate, 0.5, 0.1  # a leader's state (content irrelevant)
            for f in followers:
                body = (
                    HEADER.pack(MAGIC, 1, 1, me, f, k, _now(), theta, v, omega) + PAD
                )  # the send time is the last thing set before the tag and the send
                data = body + hmac.digest(keys[f], body, "sha256")
                if link.send(f, data):
                    sent += w <= k < w + m
                else:
                    send_drops += w <= k < w + m
        late = np.asarray(late_ns, dtype=np.int64)
        report = {
            "robot": me,
            "pid": os.getpid(),
            "sent": sent,
            "send_drops": send_drops,
            "misses": int((late > period).sum()),
            "late_p50_us": float(np.percentile(late, 50) / 1e3),
            "late_p99_us": float(np.percentile(late, 99) / 1e3),
            "late_max_us": float(late.max() / 1e3),
            "cpu_window_s": cpu1 - cpu0,
            "inbox": None if inbox is None else inbox.summary(w, w + m),
        }
        results.put(("result", me, report))
        release.wait(READY_TIMEOUT)
    except BaseException:
        results.put(("error", me, traceback.format_exc()))
    finally:
        if link is not None:
            link.close()


# --- the parent --------------------------------------------------------------------------------


def _free_ports(k: int) -> list[int]:
    socks = []
    try:
        for _ in range(k):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _check_loopback(pids: list[int]) -> str:
    """Every socket of every robot process on 127.0.0.1 / ::1, and no UDP (no scouting)."""
    try:
        import psutil  # installed with dask[distributed]
    except ImportError:
        return "not listed (no psutil); loopback by configuration only"
    tcp = 0
    for pid in pids:
        for c in psutil.Process(pid).net_connections(kind="inet"):
            addrs = [a.ip for a in (c.laddr, c.raddr) if a]
            if c.type != socket.SOCK_STREAM or any(ip not in LOOPBACK for ip in addrs):
                raise RuntimeError(f"robot pid {pid}: a non-loopback or UDP socket: {c}")
            tcp += 1
    return f"{tcp} TCP sockets, all on 127.0.0.1, no UDP"


def _sleep_until(t_ns: int) -> None:
    while (left := t_ns - _now()) > 0:
        time.sleep(left * 1e-9)


def _busy_cpu_s() -> float | None:
    """CPU seconds the whole machine has been busy (all cores; /proc/stat), None off Linux."""
    try:
        with open("/proc/stat") as f:
            user, nice, system, _idle, _iowait, irq, softirq, steal = map(
                int, f.readline().split()[1:9]
            )
    except (OSError, ValueError):
        return None
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def _end(procs: list, grace: float) -> None:
    """Join (`grace` seconds in all), then terminate, then kill: no child outlives this."""
    deadline = time.monotonic() + grace
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 2.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join(2.0)


def run(kind: str, args) -> dict:
    ctx = mp.get_context("spawn")
    n = args.robots
    ports = _free_ports(n)
    results = ctx.Queue()
    go, release = ctx.Event(), ctx.Event()
    start_ns = ctx.Value("q", 0)
    procs, finished = [], False
    try:
        for i in range(n):
            spec = {
                "robot": i,
                "robots": n,
                "transport": kind,
                "rate": args.rate,
                "seconds": args.seconds,
                "ports": ports,
            }
            p = ctx.Process(
                target=robot,
                args=(spec, results, go, start_ns, release),
                name=f"{kind}-robot-{i}",
                daemon=True,
            )
            p.start()
            procs.append(p)

        def collect(tag: str, timeout: float) -> dict:
            got, deadline = {}, time.monotonic() + timeout
            while len(got) < n:
                try:
                    what, i, payload = results.get(timeout=1.0)
                except queue.Empty:
                    dead = [p.name for p in procs if not p.is_alive()]
                    if dead or time.monotonic() > deadline:
                        raise RuntimeError(
                            f"{kind}: no {tag} from all robots (dead: {dead})"
                        ) from None
                    continue
                if what == "error":
                    raise RuntimeError(f"{kind} robot {i} failed:\n{payload}")
                got[i] = payload
            return got

        pids = collect("ready", READY_TIMEOUT + 30)
        load = os.getloadavg()
        start_ns.value = _now() + 500_000_000  # every robot's period 0, 0.5 s from now
        go.set()
        time.sleep(0.5 + WARMUP / 2)  # mid warm-up: every connection is up
        sockets = _check_loopback([pids[i] for i in range(n)])
        t0 = start_ns.value
        _sleep_until(t0 + round(WARMUP * 1e9))
        busy0 = _busy_cpu_s()
        _sleep_until(t0 + round((WARMUP + args.seconds) * 1e9))
        busy1 = _busy_cpu_s()
        reports = collect("result", DRAIN + 60)
        try:
            import psutil

            for i in range(n):
                t = psutil.Process(pids[i]).cpu_times()
                reports[i]["cpu_life_s"] = t.user + t.system
        except ImportError:
            pass
        finished = True
        busy = None if busy0 is None or busy1 is None else busy1 - busy0
        return {
            "transport": kind,
            "reports": reports,
            "sockets": sockets,
            "load": load,
            "busy_s": busy,
        }
    finally:  # normally the robots exit on `release`; on an error or Ctrl-C they are ended now
        release.set()
        _end(procs, grace=5.0 if finished else 0.0)


def wake_floor(rate: float, seconds: float = 2.0) -> str:
    """The lateness of the robots' sleep loop in this process alone: the machine's floor."""
    period, t0, late = round(1e9 / rate), _now() + 10_000_000, []
    for k in range(round(seconds * rate)):
        target, now = t0 + k * period, _now()
        if now < target:
            time.sleep((target - now) * 1e-9)
        late.append(_now() - target)
    a = np.asarray(late, dtype=np.float64) / 1e3
    return (
        f"timer wake-up floor (one idle process, the same {rate:g} Hz sleep loop, {seconds:g} s): "
        f"lateness p50 / p99 / max {np.percentile(a, 50):.0f} / {np.percentile(a, 99):.0f} / "
        f"{a.max():.0f} µs"
    )


def _installed_mb(dist: str) -> float:
    files = importlib.metadata.distribution(dist).files or []
    return sum(f.locate().stat().st_size for f in files if f.locate().exists()) / 1e6


def _version(kind: str) -> str:
    if kind == "zmq":
        import zmq

        return (
            f"pyzmq {zmq.pyzmq_version()} (libzmq {zmq.zmq_version()}), "
            f"{_installed_mb('pyzmq'):.1f} MB installed"
        )
    return (
        f"eclipse-zenoh {importlib.metadata.version('eclipse-zenoh')}, "
        f"{_installed_mb('eclipse-zenoh'):.1f} MB installed"
    )


def _stats(lat_ns: list[int]) -> tuple[str, str, str]:
    if not lat_ns:
        return "-", "-", "-"
    a = np.asarray(lat_ns, dtype=np.float64) / 1e3
    return (f"{np.percentile(a, 50):.0f}", f"{np.percentile(a, 99):.0f}", f"{a.max():.0f}")


def table(res: dict, args) -> dict:
    n, reps = args.robots, res["reports"]
    print(f"\n### {res['transport']}: {_version(res['transport'])}\n")
    print(
        f"{n} robots at {args.rate:g} Hz, {args.seconds:g} s measured after {WARMUP:g} s of "
        f"warm-up; load average at start {res['load'][0]:.2f}; sockets: {res['sockets']}"
    )
    if res["busy_s"] is not None:  # a shared machine: how much of the window others had
        own = sum(reps[i]["cpu_window_s"] for i in range(n))
        other = max(0.0, res["busy_s"] - own) / args.seconds
        print(
            f"machine busy during the window: {100 * res['busy_s'] / args.seconds:.0f} % of one "
            f"core in all, of which {100 * other:.0f} % not the robots' (others' processes, "
            f"this parent, the kernel)"
        )
    print()
    has_life = all("cpu_life_s" in reps[i] for i in range(n))
    print(
        "| robot | leader | messages | lost | latency p50 / p99 / max [µs] | deadline misses "
        "| lateness p50 / p99 / max [µs] | CPU in window [% core] |"
        + (" CPU whole life [s] |" * has_life)
    )
    print("|---|---|---|---|---|---|---|---|" + "---|" * has_life)
    all_lat: list[int] = []
    tot = {"msgs": 0, "lost": 0, "misses": 0, "cpu": 0.0, "life": 0.0, "drops": 0, "bad": 0}
    for i in range(n):
        r, box = reps[i], reps[i]["inbox"]
        lat = box["latency_ns"] if box else []
        all_lat += lat
        msgs, lost = (len(lat), box["lost"]) if box else (0, 0)
        cpu = 100 * r["cpu_window_s"] / args.seconds
        tot["msgs"] += msgs
        tot["lost"] += lost
        tot["misses"] += r["misses"]
        tot["cpu"] += cpu
        tot["life"] += r.get("cpu_life_s", 0.0)
        tot["drops"] += r["send_drops"]
        tot["bad"] += (box["bad"] + box["dup"]) if box else 0
        p50, p99, mx = _stats(lat)
        up = leader_of(i)
        print(
            f"| {i} | {'-' if up is None else up} | {msgs if box else '-'} | "
            f"{lost if box else '-'} | {p50} / {p99} / {mx} | {r['misses']} | "
            f"{r['late_p50_us']:.0f} / {r['late_p99_us']:.0f} / {r['late_max_us']:.0f} | "
            f"{cpu:.1f} |" + (f" {r['cpu_life_s']:.2f} |" if has_life else "")
        )
    p50, p99, mx = _stats(all_lat)
    print(
        f"| all | | {tot['msgs']} | {tot['lost']} | {p50} / {p99} / {mx} | {tot['misses']} | | "
        f"{tot['cpu']:.1f} |" + (f" {tot['life']:.2f} |" if has_life else "")
    )
    print(f"\nsend drops (EAGAIN) {tot['drops']}; bad or duplicated messages {tot['bad']}")
    a = np.asarray(all_lat, dtype=np.float64) / 1e3 if all_lat else np.zeros(1)
    return {
        "name": res["transport"],
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "jitter": float(np.percentile(a, 99) - np.percentile(a, 50)),
        "lost": tot["lost"],
        "misses": tot["misses"],
        "cpu": tot["cpu"],
    }


def verdict(s: list[dict]) -> str:
    if len(s) == 1:
        x = s[0]
        ok = x["p99"] <= 1000 and x["misses"] == 0 and x["lost"] == 0
        return (
            f"{x['name']}: p99 {x['p99']:.0f} µs, {x['misses']} deadline misses, {x['lost']} "
            f"lost: the target (p99 <= 1 ms, no deadline missed, nothing lost) "
            f"{'holds' if ok else 'does NOT hold'}"
        )
    a, b = sorted(s, key=lambda x: x["p99"])
    return (
        f"{a['name']} vs {b['name']}: p50 {a['p50']:.0f} vs {b['p50']:.0f} µs, p99 "
        f"{a['p99']:.0f} vs {b['p99']:.0f} µs (jitter p99-p50 {a['jitter']:.0f} vs "
        f"{b['jitter']:.0f} µs), max {a['max']:.0f} vs {b['max']:.0f} µs, lost {a['lost']} vs "
        f"{b['lost']}, deadline misses {a['misses']} vs {b['misses']}, CPU {a['cpu']:.1f} vs "
        f"{b['cpu']:.1f} % core for the fleet; lower p99: {a['name']}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--robots", type=int, default=5)
    ap.add_argument("--transport", choices=["zmq", "zenoh", "both"], default="both")
    args = ap.parse_args()
    if args.robots < 2 or args.rate <= 0 or args.seconds <= 0:
        ap.error("need --robots >= 2, --rate > 0, --seconds > 0")

    def on_term(signum, frame):
        raise SystemExit(128 + signum)  # so that run()'s finally ends the children

    signal.signal(signal.SIGTERM, on_term)
    kinds = ["zmq", "zenoh"] if args.transport == "both" else [args.transport]
    print(
        f"## transports: {args.robots} robots at {args.rate:g} Hz, {MSG_SIZE}-byte messages\n\n"
        f"Python {platform.python_version()}, Linux {platform.release()}, {os.cpu_count()} CPUs; "
        f"latency one way, send stamp to receive stamp, CLOCK_MONOTONIC"
    )
    summaries = []
    try:
        print(wake_floor(args.rate))
        for kind in kinds:
            summaries.append(table(run(kind, args), args))
            sys.stdout.flush()
    except KeyboardInterrupt:
        print("\ninterrupted; every robot process ended", file=sys.stderr)
        sys.exit(130)
    print(f"\n**verdict**: {verdict(summaries)}")


if __name__ == "__main__":
    main()
