"""The fleet's wire format: one versioned binary frame per message, authenticated with
HMAC-SHA256, and the receiver's checks (`Verifier`).

A frame is a fixed header, the payload and a 32-byte tag over both:

    magic "PX" | version u8 | kind u8 | sender u16 | receiver u16 | epoch u32 | sequence u64
    | sent f64 | payload length u16 | payload | tag (32 bytes)

in network byte order. `epoch` is the run's (random per run): a frame of another run is a
replay. `sequence` counts per link (sender, receiver-as-written) from 1. `sent` is the time [s]
the data in the frame was the sender's (simulated time in lockstep mode, wall-clock time in
realtime mode). A LEADER_STATE payload is the leader's (theta, v, omega), three float64.

Without a key (the insecure mode) the tag is 32 zero bytes and is not checked; everything else
is.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Final

from .._errors import PhalanxError

MAGIC: Final = b"PX"
VERSION: Final = 1
BROADCAST: Final = 0xFFFF  # the receiver of a frame for every follower of its sender
ROBOT_MAX: Final = 0xFFFE  # the largest robot id on the wire (0xFFFF is BROADCAST)
TAG_SIZE: Final = 32
MAX_FRAME: Final = 1024  # [bytes] a longer frame is malformed, whatever its length field says

_HEADER = struct.Struct("!2sBBHHIQdH")
HEADER_SIZE: Final = _HEADER.size  # 30 bytes
MAX_PAYLOAD: Final = MAX_FRAME - HEADER_SIZE - TAG_SIZE
_THREE = struct.Struct("!3d")
_NO_TAG = bytes(TAG_SIZE)
_U32, _U64 = 2**32 - 1, 2**64 - 1


class Kind(IntEnum):
    """What a frame carries."""

    LEADER_STATE = 1  # the leader's (theta, v, omega), what its followers' controllers use


_KINDS = {int(k): k for k in Kind}  # a dict lookup: Kind(byte) raises, and costs more
_PAYLOAD_SIZE = {Kind.LEADER_STATE: _THREE.size}


class Rejection(StrEnum):
    """Why a frame was not accepted (the `Verifier.counts` keys, with "accepted")."""

    MALFORMED = "malformed"  # not a frame of this version for this receiver from a known sender
    FORGED = "forged"  # the tag does not verify with the link's key (or there is no key)
    REPLAYED = "replayed"  # a sequence seen before or left behind by the window; another epoch
    STALE = "stale"  # the data is older than max_age, or newer than now + max_age


ACCEPTED: Final = "accepted"


class WireError(PhalanxError, ValueError):
    """A message that cannot be put on the wire as asked (an id, sequence, time or payload out
    of the frame's range)."""


@dataclass(frozen=True, slots=True)
class Message:
    """One message: a frame's header fields and its payload (`values()` decodes it)."""

    kind: Kind
    sender: int
    receiver: int
    epoch: int
    sequence: int
    sent: float
    payload: bytes

    def values(self) -> tuple[float, float, float]:
        """A LEADER_STATE's (theta, v, omega)."""
        if self.kind != Kind.LEADER_STATE or len(self.payload) != _THREE.size:
            raise WireError(
                f"message from robot {self.sender}: not a LEADER_STATE of {_THREE.size} bytes "
                f"(kind {int(self.kind)}, {len(self.payload)} bytes)"
            )
        theta, v, omega = _THREE.unpack(self.payload)
        if not (math.isfinite(theta) and math.isfinite(v) and math.isfinite(omega)):
            raise WireError(f"message from robot {self.sender}: a non-finite leader state")
        return theta, v, omega


def leader_state(values: Iterable[float]) -> bytes:
    """The LEADER_STATE payload of (theta, v, omega); all three must be finite."""
    vals = tuple(float(x) for x in values)
    if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
        raise WireError(f"a leader state is three finite numbers (theta, v, omega), not {vals}")
    return _THREE.pack(*vals)


def _check_fields(m: Message) -> None:
    """The ranges the header can hold; a sender or caller bug, said before packing."""
    problems = []
    if int(m.kind) not in _KINDS:
        problems.append(f"unknown kind {m.kind}")
    elif len(m.payload) != _PAYLOAD_SIZE[Kind(m.kind)]:
        problems.append(f"a {Kind(m.kind).name} payload of {len(m.payload)} bytes")
    if not 0 <= m.sender <= ROBOT_MAX:
        problems.append(f"sender {m.sender} outside 0..{ROBOT_MAX}")
    if not 0 <= m.receiver <= BROADCAST:
        problems.append(f"receiver {m.receiver} outside 0..{BROADCAST}")
    if not 0 <= m.epoch <= _U32:
        problems.append(f"epoch {m.epoch} outside 0..2^32-1")
    if not 1 <= m.sequence <= _U64:
        problems.append(f"sequence {m.sequence} outside 1..2^64-1")
    if not math.isfinite(m.sent):
        problems.append(f"sent time {m.sent}")
    if problems:
        raise WireError(f"message from robot {m.sender} cannot be sent: {', '.join(problems)}")


def encode(message: Message, key: bytes | None) -> bytes:
    """The frame of `message`, tagged with the link's `key` (None: insecure, a zero tag)."""
    _check_fields(message)
    body = (
        _HEADER.pack(
            MAGIC,
            VERSION,
            int(message.kind),
            message.sender,
            message.receiver,
            message.epoch,
            message.sequence,
            message.sent,
            len(message.payload),
        )
        + message.payload
    )
    if key is None:
        return body + _NO_TAG
    return body + hmac.digest(key, body, "sha256")


class _Window:
    """RFC 4303's anti-replay window (section 3.4.3) of one link: the highest sequence
    accepted and a bitmap of the `size` sequences up to it (bit k: highest - k was accepted).
    A Python int holds the bitmap, so any size works; shifts are bounded by the size."""

    __slots__ = ("bitmap", "highest")

    def __init__(self) -> None:
        self.highest = 0  # sequences start at 1: the first one is always ahead
        self.bitmap = 0

    def fresh(self, sequence: int, size: int) -> bool:
        if sequence > self.highest:
            return True
        behind = self.highest - sequence
        return behind < size and not (self.bitmap >> behind) & 1

    def accept(self, sequence: int, size: int) -> None:
        """Mark `sequence` seen; only after its tag verified and every check passed."""
        ahead = sequence - self.highest
        if ahead > 0:
            # the shift is bounded: a jump of a window or more starts the bitmap afresh
            self.bitmap = 1 if ahead >= size else ((self.bitmap << ahead) | 1) & ((1 << size) - 1)
            self.highest = sequence
        else:
            self.bitmap |= 1 << -ahead


class Verifier:
    """The checks of one receiving robot: `check(frame, now)` gives the Message, or why not.

    `keys` maps (sender, receiver) links to their secrets (None: insecure, tags not checked);
    the frames from sender s verify with keys[(s, receiver)]. A BROADCAST frame verifies with
    the same key, so it is accepted by every follower only with one key per sender. `senders`
    are the robots this one listens to (default: those with a key to it; in insecure mode
    any). `max_age` [s] bounds |now - sent|; `window` is the anti-replay window's size in
    sequences, one window per (sender, receiver as written in the frame) link.

    The checks run in this order, so that nothing but a verified frame changes the state:
    parse (malformed), tag (forged), epoch and window (replayed: a frame of another epoch was
    captured in another run), age (stale); then the window moves. `counts` tallies every
    outcome. No input raises.
    """

    def __init__(
        self,
        keys: Mapping[tuple[int, int], bytes] | None,
        receiver: int,
        epoch: int,
        max_age: float,
        window: int = 64,
        *,
        senders: Collection[int] | None = None,
    ):
        if not 0 <= receiver <= ROBOT_MAX:
            raise WireError(f"receiver {receiver} outside 0..{ROBOT_MAX}")
        if not 0 <= epoch <= _U32:
            raise WireError(f"epoch {epoch} outside 0..2^32-1")
        if not max_age > 0:  # also refuses NaN; math.inf turns the age check off
            raise WireError(f"max_age must be > 0 s, not {max_age}")
        if not 1 <= window <= 2**16:
            raise WireError(f"the replay window holds 1 to 65536 sequences, not {window}")
        self.receiver = receiver
        self.epoch = epoch
        self.max_age = float(max_age)
        self.window = window
        self.insecure = keys is None
        # one keyed HMAC per link, copied per frame: the key schedule is paid once
        self._macs = {
            s: hmac.new(k, digestmod=hashlib.sha256)
            for (s, r), k in (keys or {}).items()
            if r == receiver
        }
        if senders is not None:
            self._senders: Collection[int] | None = frozenset(senders)
        else:
            self._senders = None if keys is None else frozenset(self._macs)
        self._windows: dict[tuple[int, int], _Window] = {}
        self.counts: dict[str, int] = {ACCEPTED: 0, **{r.value: 0 for r in Rejection}}

    def _reject(self, why: Rejection) -> Rejection:
        self.counts[why] += 1
        return why

    def check(self, frame: bytes, now: float) -> Message | Rejection:
        """The Message in `frame` if it passes every check at time `now` [s], else why not."""
        n = len(frame)
        if not HEADER_SIZE + TAG_SIZE <= n <= MAX_FRAME:
            return self._reject(Rejection.MALFORMED)
        magic, version, kind_byte, sender, receiver, epoch, sequence, sent, length = (
            _HEADER.unpack_from(frame)
        )
        kind = _KINDS.get(kind_byte)
        if (
            magic != MAGIC
            or version != VERSION
            or kind is None
            or length != _PAYLOAD_SIZE[kind]
            or n != HEADER_SIZE + length + TAG_SIZE
            or (receiver != self.receiver and receiver != BROADCAST)
            or sequence == 0
            or not math.isfinite(sent)
            or (self._senders is not None and sender not in self._senders)
        ):
            return self._reject(Rejection.MALFORMED)
        end = HEADER_SIZE + length
        payload = bytes(frame[HEADER_SIZE:end])
        if kind == Kind.LEADER_STATE and not all(map(math.isfinite, _THREE.unpack(payload))):
            return self._reject(Rejection.MALFORMED)

        if not self.insecure:
            base = self._macs.get(sender)
            if base is None:
                return self._reject(Rejection.FORGED)
            mac = base.copy()
            mac.update(frame[:end])
            if not hmac.compare_digest(mac.digest(), frame[end:]):
                return self._reject(Rejection.FORGED)

        link = (sender, receiver)
        window = self._windows.get(link)
        if epoch != self.epoch or (window is not None and not window.fresh(sequence, self.window)):
            return self._reject(Rejection.REPLAYED)
        if not -self.max_age <= now - sent <= self.max_age:  # a NaN `now` is stale too
            return self._reject(Rejection.STALE)

        if window is None:
            window = self._windows[link] = _Window()
        window.accept(sequence, self.window)
        self.counts[ACCEPTED] += 1
        return Message(kind, sender, receiver, epoch, sequence, sent, payload)
