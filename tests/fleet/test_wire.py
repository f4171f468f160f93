"""The fleet's wire format (fleet/_wire.py): the frame's layout and round trip, and the
receiver's checks: every bit flip, forged tags, replays in and out of the window (RFC 4303
3.4.3, against a model of it), other epochs, stale data, malformed and arbitrary bytes, the
insecure mode; nothing but a verified frame moves the window, and no input raises."""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phalanx.fleet._wire import (
    BROADCAST,
    HEADER_SIZE,
    MAX_FRAME,
    TAG_SIZE,
    VERSION,
    Kind,
    Message,
    Rejection,
    Verifier,
    WireError,
    encode,
    leader_state,
)

KEY = bytes(range(32))
LEADER, ME = 0, 1  # the link under test: robot 0 sends to robot 1
KEYS = {(LEADER, ME): KEY, (LEADER, 2): secrets.token_bytes(32)}
EPOCH = 0x1234_5678
MAX_AGE = 0.5  # [s]
NOW = 10.0  # [s] the receiver's clock in most tests
STATE = (0.25, 1.5, -0.125)  # (theta, v, omega)
LAYOUT = struct.Struct(">2sBBHHIQdH")  # the documented header, written out independently


def message(sequence: int = 1, **fields) -> Message:
    base = dict(
        kind=Kind.LEADER_STATE,
        sender=LEADER,
        receiver=ME,
        epoch=EPOCH,
        sequence=sequence,
        sent=NOW - 0.1,
        payload=leader_state(STATE),
    )
    return Message(**{**base, **fields})


def frame(sequence: int = 1, key: bytes | None = KEY, **fields) -> bytes:
    return encode(message(sequence, **fields), key)


def verifier(keys=KEYS, **kw) -> Verifier:
    return Verifier(keys, **{"receiver": ME, "epoch": EPOCH, "max_age": MAX_AGE, **kw})


def hand_made(*, payload: bytes = leader_state(STATE), key: bytes | None = KEY, **header) -> bytes:
    """A frame packed here, field by field, tagged with `key` (None: a zero tag)."""
    fields = dict(
        magic=b"PX",
        version=VERSION,
        kind=1,
        sender=LEADER,
        receiver=ME,
        epoch=EPOCH,
        sequence=1,
        sent=NOW,
        length=len(payload),
    )
    body = LAYOUT.pack(*{**fields, **header}.values()) + payload
    tag = bytes(32) if key is None else hmac.new(key, body, hashlib.sha256).digest()
    return body + tag


# --- the frame ------------------------------------------------------------------------------


def test_the_frame_is_the_documented_layout():
    f = frame(sequence=7)
    assert len(f) == HEADER_SIZE + 24 + TAG_SIZE == 86
    assert LAYOUT.unpack_from(f) == (b"PX", 1, 1, LEADER, ME, EPOCH, 7, NOW - 0.1, 24)
    assert struct.unpack_from(">3d", f, HEADER_SIZE) == STATE
    assert f[-TAG_SIZE:] == hmac.new(KEY, f[:-TAG_SIZE], hashlib.sha256).digest()
    assert f == hand_made(sequence=7, sent=NOW - 0.1)


def test_round_trip():
    v = verifier()
    m = message(sequence=3)
    got = v.check(encode(m, KEY), NOW)
    assert got == m and isinstance(got, Message)
    assert got.values() == STATE and isinstance(got.payload, bytes)
    assert v.counts == {"accepted": 1, "malformed": 0, "forged": 0, "replayed": 0, "stale": 0}


@given(
    sender=st.sampled_from([LEADER, 2, 7, 0xFFFE]),
    broadcast=st.booleans(),
    epoch=st.integers(0, 2**32 - 1),
    sequence=st.integers(1, 2**64 - 1),
    age=st.floats(-MAX_AGE, MAX_AGE),
    state=st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 3),
)
@settings(max_examples=200, deadline=None)
def test_round_trip_of_any_fields(sender, broadcast, epoch, sequence, age, state):
    key = secrets.token_bytes(32)
    m = message(
        sequence,
        sender=sender,
        receiver=BROADCAST if broadcast else ME,
        epoch=epoch,
        sent=NOW - age,
        payload=leader_state(state),
    )
    got = Verifier({(sender, ME): key}, ME, epoch, MAX_AGE).check(encode(m, key), NOW)
    assert got == m
    assert isinstance(got, Message) and got.values() == state


def test_memoryviews_are_frames_too():
    got = verifier().check(memoryview(frame()), NOW)
    assert got == message() and isinstance(got, Message) and type(got.payload) is bytes


def test_broadcast_and_direct_frames_count_apart():
    """Each link of the frame (sender, receiver as written) has its own sequence counter."""
    v = verifier()
    assert isinstance(v.check(frame(1), NOW), Message)
    assert isinstance(v.check(frame(1, receiver=BROADCAST), NOW), Message)
    assert v.check(frame(1, receiver=BROADCAST), NOW) == Rejection.REPLAYED


# --- tampering --------------------------------------------------------------------------------


def test_every_single_bit_flip_is_rejected():
    good = frame(sequence=5)
    v = verifier()
    reasons = set()
    for bit in range(len(good) * 8):
        flipped = bytearray(good)
        flipped[bit // 8] ^= 1 << (bit % 8)
        got = v.check(bytes(flipped), NOW)
        assert isinstance(got, Rejection), f"bit {bit} flipped was accepted"
        reasons.add(got)
    assert reasons == {Rejection.MALFORMED, Rejection.FORGED}
    assert v.counts["accepted"] == 0
    assert v.check(good, NOW) == message(sequence=5)  # nothing rejected moved the window


def test_frames_tagged_with_another_key_are_all_forged():
    v = verifier()
    for seq in range(1, 3001):
        assert v.check(frame(seq, key=secrets.token_bytes(32)), NOW) == Rejection.FORGED
    for seq in range(1, 501):  # a random tag on a genuine header
        f = frame(seq)
        assert v.check(f[:-TAG_SIZE] + secrets.token_bytes(TAG_SIZE), NOW) == Rejection.FORGED
    assert v.counts["forged"] == 3500 and v.counts["accepted"] == 0


def test_an_untagged_frame_is_forged_for_a_secure_receiver():
    assert verifier().check(frame(key=None), NOW) == Rejection.FORGED


def test_a_sender_without_a_key_is_forged():
    v = verifier(senders=[LEADER, 3])
    assert v.check(frame(sender=3, key=KEY), NOW) == Rejection.FORGED


def test_a_forged_frame_does_not_move_the_window():
    """A frame far ahead with a bad tag must not push the genuine sequences out of the window."""
    v = verifier()
    for seq in range(1, 6):
        assert isinstance(v.check(frame(seq), NOW), Message)
    assert v.check(frame(2**63, key=secrets.token_bytes(32)), NOW) == Rejection.FORGED
    assert v.check(frame(2**64 - 1, key=b"guess"), NOW) == Rejection.FORGED
    assert v.check(frame(6), NOW) == message(6)
    assert v.check(frame(4), NOW) == Rejection.REPLAYED


# --- replays ----------------------------------------------------------------------------------


def test_replays_inside_and_outside_the_window_are_all_rejected():
    v = verifier()
    frames = [frame(seq) for seq in range(1, 1001)]
    assert all(isinstance(v.check(f, NOW), Message) for f in frames)
    for f in frames:  # the last 64 are in the window, the others behind it
        assert v.check(f, NOW) == Rejection.REPLAYED
    assert v.counts["replayed"] == 1000


def test_out_of_order_sequences_in_the_window_are_accepted_once():
    v = verifier()
    assert isinstance(v.check(frame(100), NOW), Message)
    late = range(99, 36, -1)  # 100 - 37 = 63: the oldest the 64-sequence window holds
    for seq in late:
        assert v.check(frame(seq), NOW) == message(seq)
    for seq in late:
        assert v.check(frame(seq), NOW) == Rejection.REPLAYED
    assert v.check(frame(36), NOW) == Rejection.REPLAYED  # never seen, but behind the window
    assert v.check(frame(200), NOW) == message(200)  # a jump of more than a window
    assert v.check(frame(137), NOW) == message(137)
    assert v.check(frame(136), NOW) == Rejection.REPLAYED


@given(
    window=st.sampled_from([1, 2, 8, 64, 100]),
    sequences=st.lists(st.integers(1, 300), max_size=120),
)
@settings(max_examples=200, deadline=None)
def test_the_window_is_rfc_4303s(window, sequences):
    """Accepted iff never accepted before and less than `window` behind the highest accepted."""
    v = verifier(window=window)
    seen: set[int] = set()
    for seq in sequences:
        highest = max(seen, default=0)
        expected = seq not in seen and highest - seq < window
        got = v.check(frame(seq), NOW)
        assert isinstance(got, Message) == expected, (seq, highest, sorted(seen))
        if expected:
            seen.add(seq)
        else:
            assert got == Rejection.REPLAYED


def test_a_frame_of_another_epoch_is_a_replay():
    v = verifier()
    assert v.check(frame(1, epoch=EPOCH + 1), NOW) == Rejection.REPLAYED
    assert v.check(frame(2**40, epoch=0), NOW) == Rejection.REPLAYED
    assert v.check(frame(1, epoch=EPOCH + 1, key=b"wrong"), NOW) == Rejection.FORGED  # tag first
    assert v.check(frame(1), NOW) == message(1)  # the window did not move


# --- age --------------------------------------------------------------------------------------


def test_stale_and_future_data_are_rejected():
    v = verifier()
    assert v.check(frame(1, sent=NOW - MAX_AGE - 1e-6), NOW) == Rejection.STALE
    assert v.check(frame(2, sent=NOW + MAX_AGE + 1e-6), NOW) == Rejection.STALE
    assert v.check(frame(3, sent=0.0), 1e9) == Rejection.STALE
    assert v.check(frame(4, sent=NOW), math.nan) == Rejection.STALE
    assert v.check(frame(1000, sent=-1.0), NOW) == Rejection.STALE  # the window did not move
    assert isinstance(v.check(frame(5, sent=NOW - MAX_AGE), NOW), Message)
    assert isinstance(v.check(frame(6, sent=NOW + MAX_AGE), NOW), Message)
    assert isinstance(v.check(frame(1), NOW), Message)  # 1 was stale, never accepted
    assert v.counts["stale"] == 5 and v.counts["accepted"] == 3


def test_a_replay_is_a_replay_before_it_is_stale():
    v = verifier()
    f = frame(1, sent=NOW)
    assert isinstance(v.check(f, NOW), Message)
    assert v.check(f, NOW + 100) == Rejection.REPLAYED


def test_an_infinite_max_age_turns_the_age_check_off():
    assert isinstance(verifier(max_age=math.inf).check(frame(sent=-1e300), 1e300), Message)


# --- malformed and arbitrary input -----------------------------------------------------------


@pytest.mark.parametrize(
    "header, payload",
    [
        ({"magic": b"XP"}, None),
        ({"version": VERSION + 1}, None),
        ({"version": 0}, None),
        ({"kind": 0}, None),
        ({"kind": 2}, None),
        ({"receiver": 2}, None),  # a frame of another follower
        ({"sender": 9}, None),  # no one this robot listens to
        ({"sequence": 0}, None),  # sequences start at 1
        ({"sent": math.nan}, None),
        ({"sent": math.inf}, None),
        ({"length": 23}, None),
        ({"length": 25}, None),
        ({}, struct.pack(">3d", 0.0, math.nan, 0.0)),
        ({}, struct.pack(">3d", math.inf, 0.0, 0.0)),
        ({}, struct.pack(">2d", 0.0, 1.0)),
        ({}, struct.pack(">4d", 0.0, 1.0, 2.0, 3.0)),
    ],
)
def test_malformed_frames_are_rejected_even_with_a_good_tag(header, payload):
    key = KEYS.get((header.get("sender", LEADER), header.get("receiver", ME)), KEY)
    kw = {"payload": payload} if payload is not None else {}
    assert verifier().check(hand_made(key=key, **kw, **header), NOW) == Rejection.MALFORMED


def test_a_hand_made_frame_is_accepted():
    """The malformed cases above differ from this one by the one field they name."""
    assert verifier().check(hand_made(), NOW) == message(1, sent=NOW)


@given(st.binary(max_size=2 * MAX_FRAME))
@settings(max_examples=500, deadline=None)
def test_arbitrary_bytes_never_raise_and_are_rejected(data):
    assert isinstance(verifier().check(data, NOW), Rejection)
    assert isinstance(verifier(keys=None).check(data, NOW), Rejection)


@given(st.integers(0, 85), st.binary(min_size=1, max_size=2 * MAX_FRAME))
@settings(max_examples=300, deadline=None)
def test_truncated_and_extended_frames_are_rejected(cut, extra):
    good = frame()
    for keys in (KEYS, None):
        v = verifier(keys=keys)
        assert v.check(good[:cut], NOW) == Rejection.MALFORMED
        assert v.check(good + extra, NOW) == Rejection.MALFORMED
    spliced = good[:cut] + extra  # of the right length, with a new tag byte or more, at times
    assert spliced == good or isinstance(verifier().check(spliced, NOW), Rejection)


@given(st.binary(min_size=1, max_size=HEADER_SIZE + 24 + TAG_SIZE))
@settings(max_examples=300, deadline=None)
def test_a_valid_header_with_random_rest_is_rejected(rest):
    good = frame()
    data = good[: len(good) - len(rest)] + rest
    if data != good:
        assert isinstance(verifier().check(data, NOW), Rejection)


def test_oversized_frames_are_malformed():
    v = verifier()
    big = hand_made(payload=bytes(MAX_FRAME), length=MAX_FRAME)
    assert len(big) > MAX_FRAME and v.check(big, NOW) == Rejection.MALFORMED
    assert v.check(bytes(10**6), NOW) == Rejection.MALFORMED
    assert v.check(b"", NOW) == Rejection.MALFORMED


# --- insecure mode ----------------------------------------------------------------------------


def test_insecure_mode_accepts_untagged_frames_and_still_rejects_replays():
    v = verifier(keys=None)
    f = frame(1, key=None)
    assert f[-TAG_SIZE:] == bytes(TAG_SIZE)
    assert v.check(f, NOW) == message(1)
    assert v.check(f, NOW) == Rejection.REPLAYED
    assert v.check(frame(2, key=None, epoch=EPOCH + 1), NOW) == Rejection.REPLAYED
    assert v.check(frame(3, key=None, sent=0.0), NOW) == Rejection.STALE
    assert v.check(frame(4, key=None, receiver=5), NOW) == Rejection.MALFORMED
    assert v.check(frame(5, key=None)[:-1], NOW) == Rejection.MALFORMED
    assert v.check(frame(6, key=KEY), NOW) == message(6)  # the tag is not looked at
    assert v.counts == {"accepted": 2, "malformed": 2, "forged": 0, "replayed": 2, "stale": 1}


def test_insecure_mode_can_still_name_its_senders():
    v = verifier(keys=None, senders=[LEADER])
    assert v.check(frame(1, key=None, sender=4), NOW) == Rejection.MALFORMED
    assert isinstance(v.check(frame(1, key=None), NOW), Message)


# --- what cannot be sent ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "fields",
    [
        {"sender": -1},
        {"sender": BROADCAST},
        {"receiver": 0x10000},
        {"epoch": 2**32},
        {"sequence": 0},
        {"sequence": 2**64},
        {"sent": math.nan},
        {"sent": -math.inf},
        {"payload": b"\0" * 23},
        {"kind": 7},
    ],
)
def test_a_message_out_of_the_frames_range_cannot_be_encoded(fields):
    with pytest.raises(WireError, match="cannot be sent"):
        encode(message(**{"sequence": 1, **fields}), KEY)


@pytest.mark.parametrize("values", [(0.0, 1.0), (0.0, 1.0, 2.0, 3.0), (0.0, math.nan, 0.0)])
def test_a_leader_state_is_three_finite_numbers(values):
    with pytest.raises(WireError, match="three finite numbers"):
        leader_state(values)


def test_values_refuses_a_payload_that_is_not_a_leader_state():
    with pytest.raises(WireError, match="non-finite"):
        message(payload=struct.pack(">3d", 0.0, math.inf, 0.0)).values()
    with pytest.raises(WireError, match="not a LEADER_STATE"):
        message(payload=b"\0" * 8).values()


@pytest.mark.parametrize(
    "kw",
    [{"max_age": 0.0}, {"max_age": math.nan}, {"window": 0}, {"receiver": BROADCAST}],
)
def test_a_verifier_out_of_range_is_refused(kw):
    with pytest.raises(WireError):
        verifier(**kw)
