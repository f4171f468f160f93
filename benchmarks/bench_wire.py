"""The fleet's wire format: the cost of a tag and of a receiver's checks per message, and the
checks' rejection rates on hostile input.

    python benchmarks/bench_wire.py [--count 100000] [--repeats 5]

Times (microseconds per message, the median of `--repeats` passes over `--count` messages,
frames built beforehand so that only the timed call is measured):

- tag: one HMAC-SHA256 over a LEADER_STATE frame's header and payload (the Verifier's way: a
  keyed HMAC copied per message); encode: the whole frame, packed and tagged (and untagged,
  the insecure mode);
- verify: `Verifier.check` of genuine frames, all accepted (secure and insecure), and of the
  frames it rejects (forged: a tag of another key; replayed: seen before).

Checks, `--count` each: frames tagged with a random key, all forged; every accepted frame sent
again, in random order, all replayed; random byte strings (of random length up to twice
MAX_FRAME, and a genuine frame's header followed by a random payload and tag), all rejected
and none raising. The script exits 1 if a check fails.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import random
import secrets
import statistics
import sys
import time
from collections.abc import Callable, Sequence

from phalanx.fleet._wire import (
    HEADER_SIZE,
    MAX_FRAME,
    TAG_SIZE,
    Kind,
    Message,
    Rejection,
    Verifier,
    encode,
    leader_state,
)

KEY = secrets.token_bytes(32)
SENDER, RECEIVER, EPOCH = 0, 1, secrets.randbits(32)
SENT = 100.0  # [s] every frame's data time; the receiver's clock reads the same
MAX_AGE = 1.0  # [s]


def _messages(count: int, start: int = 1) -> list[Message]:
    payload = leader_state((0.3, 1.2, -0.05))
    return [
        Message(Kind.LEADER_STATE, SENDER, RECEIVER, EPOCH, seq, SENT, payload)
        for seq in range(start, start + count)
    ]


def _verifier(secure: bool = True) -> Verifier:
    keys = {(SENDER, RECEIVER): KEY} if secure else None
    return Verifier(keys, RECEIVER, EPOCH, MAX_AGE)


def _checking(frames: Sequence[bytes], secure: bool = True, seen: bool = False) -> float:
    """The time [s] of one fresh Verifier's checks of `frames` (seen: after it accepted them
    once, so that all are replays)."""
    v = _verifier(secure)
    if seen:
        for f in frames:
            v.check(f, SENT)
    t = time.perf_counter()
    for f in frames:
        v.check(f, SENT)
    return time.perf_counter() - t


def _timings(count: int, repeats: int) -> list[tuple[str, float]]:
    messages = _messages(count)
    secure = [encode(m, KEY) for m in messages]
    insecure = [encode(m, None) for m in messages]
    forged = [encode(m, secrets.token_bytes(32)) for m in messages]
    bodies = [f[:-TAG_SIZE] for f in secure]
    base = hmac.new(KEY, digestmod=hashlib.sha256)

    def tag() -> float:
        t = time.perf_counter()
        for body in bodies:
            mac = base.copy()
            mac.update(body)
            mac.digest()
        return time.perf_counter() - t

    def encoding(key: bytes | None) -> Callable[[], float]:
        def run() -> float:
            t = time.perf_counter()
            for m in messages:
                encode(m, key)
            return time.perf_counter() - t

        return run

    runs: list[tuple[str, Callable[[], float]]] = [
        ("tag (HMAC-SHA256, keyed copy)", tag),
        ("encode + tag", encoding(KEY)),
        ("encode, insecure (no tag)", encoding(None)),
        ("verify, accepted", lambda: _checking(secure)),
        ("verify, accepted, insecure", lambda: _checking(insecure, secure=False)),
        ("verify, forged", lambda: _checking(forged)),
        ("verify, replayed", lambda: _checking(secure, seen=True)),
    ]
    return [
        (name, statistics.median(run() / count * 1e6 for _ in range(repeats))) for name, run in runs
    ]


def _rejected(v: Verifier, frames: Sequence[bytes]) -> tuple[int, int, int, dict[str, int]]:
    """(rejected, accepted, exceptions) over `frames`, and the verifier's counts."""
    rejected = accepted = raised = 0
    for f in frames:
        try:
            got = v.check(f, SENT)
        except Exception:
            raised += 1
            continue
        if isinstance(got, Rejection):
            rejected += 1
        else:
            accepted += 1
    return rejected, accepted, raised, dict(v.counts)


def _checks(count: int) -> list[tuple[str, int, int, int, int, str]]:
    rng = random.Random(27)
    rows = []
    messages = _messages(count)

    forged = [encode(m, secrets.token_bytes(32)) for m in messages]
    rows.append(("forged (a random key)", count, *_rejected(_verifier(), forged)))

    genuine = [encode(m, KEY) for m in messages]
    v = _verifier()
    first = _rejected(v, genuine)
    if first[:3] != (0, count, 0):
        sys.exit(f"genuine frames not all accepted: {first}")
    shuffled = genuine[:]
    rng.shuffle(shuffled)  # in and out of the window, in any order
    rows.append(("replayed (every accepted frame)", count, *_rejected(v, shuffled)))

    noise = [os.urandom(rng.randrange(2 * MAX_FRAME)) for _ in range(count)]
    rows.append(("random bytes (any length)", count, *_rejected(_verifier(), noise)))
    tails = [f[:HEADER_SIZE] + os.urandom(len(f) - HEADER_SIZE) for f in genuine]
    rows.append(("genuine header, random rest", count, *_rejected(_verifier(), tails)))
    return [
        (
            name,
            n,
            rejected,
            accepted,
            raised,
            ", ".join(f"{k} {c}" for k, c in counts.items() if c and k != "accepted"),
        )
        for name, n, rejected, accepted, raised, counts in rows
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--count", type=int, default=100_000, help="messages per pass and per check")
    p.add_argument("--repeats", type=int, default=5, help="timed passes (the median is kept)")
    args = p.parse_args()
    if args.count < 1 or args.repeats < 1:
        p.error("--count and --repeats must be at least 1")

    size = len(encode(_messages(1)[0], KEY))
    print(
        f"fleet wire format: a LEADER_STATE frame of {size} bytes, {args.count} messages per "
        f"pass, median of {args.repeats}; Python {sys.version.split()[0]}, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}"
    )
    print(f"\n{'per message':<34}{'[µs]':>8}")
    for name, us in _timings(args.count, args.repeats):
        print(f"  {name:<32}{us:>8.2f}")

    rows = _checks(args.count)
    print(f"\n{'check':<34}{'frames':>8}{'rejected':>10}{'accepted':>10}{'raised':>8}   why")
    failed = False
    for name, n, rejected, accepted, raised, why in rows:
        print(f"  {name:<32}{n:>8}{rejected:>10}{accepted:>10}{raised:>8}   {why}")
        failed |= rejected != n or accepted or raised
    print("\nall hostile frames rejected, none raised" if not failed else "\nCHECK FAILED")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
