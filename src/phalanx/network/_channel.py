"""The network between a leader and its followers as packets: broadcast at a fixed rate,
delayed (constant plus a seeded jitter), lost (Bernoulli or Gilbert-Elliott bursts), held by
the receiver until a newer one arrives; and the two attacks on packets rather than on values,
denial of service (every packet of a window lost) and replay (the packet sent `lag` seconds
earlier resent in place of the current one).

One link per follower (its incoming link, indexed by follower slot). A packet sent at s carries
the leader's (theta, v, omega) at s plus the false data of eq. (5) at s; it arrives at
s + delay + jitter * u, u ~ U(0, 1). At each sample the receiver takes, of the packets arrived
and not lost, the one sent last, if it is newer than what it holds. At t = 0 every follower
holds the leader's initial packet.

Gilbert-Elliott: a two-state Markov chain advanced once per packet, good -> bad with
probability p, bad -> good with probability r; a packet is lost with probability `loss_good`
in the good state and `loss_bad` in the bad one. With loss_good = 0, loss_bad = 1 the long-run
loss rate is p / (p + r) and a burst lasts 1 / r packets on average; Bernoulli loss is the
chain that never leaves the good state, with loss_good = the rate.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

ARRIVAL_TOLERANCE = 1e-9  # [s] (sim/_sampled.TIME_TOLERANCE)


class Windows(eqx.Module):
    """Time windows [start, end) per link (leaves (K,)); `link` is the receiver's slot."""

    link: Array  # (K,) int
    start: Array  # (K,)
    end: Array  # (K,)
    lag: Array  # (K,) replay: how old the resent packet is [s] (0 for denial of service)

    def active(self, t: Array, n_links: int) -> tuple[Array, Array]:
        """((F,) bool: a window is open on the link at t, (F,) its lag)."""
        on = (t >= self.start) & (t < self.end)
        hit = on[:, None] & (self.link[:, None] == jnp.arange(n_links)[None, :])  # (K, F)
        lag = jnp.max(jnp.where(hit, self.lag[:, None], 0.0), axis=0, initial=0.0)
        return jnp.any(hit, axis=0), lag


def no_windows() -> Windows:
    empty = jnp.zeros(0)
    return Windows(jnp.zeros(0, int), empty, empty, empty)


class LinkState(NamedTuple):
    """What the network holds at a sample (leaves with a trailing link axis F)."""

    sent: Array  # (P, F) send times of the packets in flight (ring buffer of P slots)
    arrives: Array  # (P, F)
    content: Array  # (P, F, 3)
    false: Array  # (P, F, 3) the false data of eq. (5) in each packet (0 in a replayed one)
    stamp: Array  # (P, F) when each packet's data was the leader's (a replayed one: earlier)
    delivered: Array  # (P, F) bool: not lost (still to be looked at)
    history_time: Array  # (H, F) send times of the leader's clean packets (for replay)
    history: Array  # (H, F, 3)
    n_sent: Array  # (F,) int: packets sent so far
    n_lost: Array  # (F,) int: of them lost (the loss model or a denial of service)
    bad: Array  # (F,) bool: the Gilbert-Elliott chain is in its bad state
    held: Array  # (F, 3) what the receiver holds
    held_time: Array  # (F,) when that was sent (-inf: the packet of t = 0)
    held_false: Array  # (F, 3) the false data in it
    held_stamp: Array  # (F,) when its data was the leader's (0: the packet of t = 0)


class Network(eqx.Module):
    """Every follower's incoming link (leaves (F,)); buffer sizes are static."""

    every: Array  # (F,) int: a packet every `every` control periods (the message rate)
    delay: Array  # (F,) [s]
    jitter: Array  # (F,) [s]
    p_bad: Array  # (F,) good -> bad per packet
    p_good: Array  # (F,) bad -> good per packet
    loss_good: Array  # (F,)
    loss_bad: Array  # (F,)
    dos: Windows
    replay: Windows
    in_flight: int = eqx.field(static=True)  # ring buffer slots P
    kept: int = eqx.field(static=True)  # history slots H (replay)
    reach: Array | None = None  # (F,) [m] the link's range: a packet sent farther is lost

    def initial_state(self, first: Array) -> LinkState:
        """Every receiver holds `first` (F, 3), the packet of t = 0."""
        n = first.shape[0]
        never = jnp.full((self.in_flight, n), -jnp.inf)
        return LinkState(
            sent=never,
            arrives=jnp.full((self.in_flight, n), jnp.inf),
            content=jnp.zeros((self.in_flight, n, 3)),
            false=jnp.zeros((self.in_flight, n, 3)),
            stamp=jnp.zeros((self.in_flight, n)),
            delivered=jnp.zeros((self.in_flight, n), bool),
            history_time=jnp.full((self.kept, n), -jnp.inf),
            history=jnp.broadcast_to(first, (self.kept, n, 3)),
            n_sent=jnp.zeros(n, int),
            n_lost=jnp.zeros(n, int),
            bad=jnp.zeros(n, bool),
            held=first,
            held_time=jnp.full(n, -jnp.inf),
            held_false=jnp.zeros((n, 3)),
            held_stamp=jnp.zeros(n),
        )

    def send(
        self,
        s: LinkState,
        t: Array,
        due: Array,
        clean: Array,
        attack: Array,
        key: Array,
        distance: Array | None = None,
    ) -> LinkState:
        """The packets broadcast at t on the links `due` (F,) (their message period is up):
        the clean data (F, 3) plus the false data `attack` (F, 3), or a replayed packet; a
        link whose ends are `distance` (F,) apart beyond its `reach` loses its packet."""
        n = clean.shape[0]
        links = jnp.arange(n)
        slot_h = s.n_sent % self.kept
        history_time = s.history_time.at[slot_h, links].set(
            jnp.where(due, t, s.history_time[slot_h, links])
        )
        history = s.history.at[slot_h, links].set(
            jnp.where(due[:, None], clean, s.history[slot_h, links])
        )
        replaying, lag = self.replay.active(t, n)
        old, old_time = _latest_before(history_time, history, t - lag)
        content = jnp.where(replaying[:, None], old, clean + attack)
        u_chain, u_loss, u_jitter = jax.random.uniform(key, (3, n), dtype=t.dtype)
        bad = jnp.where(s.bad, u_chain >= self.p_good, u_chain < self.p_bad)
        bad = jnp.where(due, bad, s.bad)
        lost = u_loss < jnp.where(bad, self.loss_bad, self.loss_good)
        lost = lost | self.dos.active(t, n)[0]
        if self.reach is not None and distance is not None:
            lost = lost | (distance > self.reach)
        slot = s.n_sent % self.in_flight
        put = lambda buf, new: buf.at[slot, links].set(  # noqa: E731
            jnp.where(due.reshape(-1, *([1] * (new.ndim - 1))), new, buf[slot, links])
        )
        return s._replace(
            sent=put(s.sent, jnp.broadcast_to(t, (n,))),
            arrives=put(s.arrives, t + self.delay + self.jitter * u_jitter),
            content=put(s.content, content),
            false=put(s.false, jnp.where(replaying[:, None], 0.0, attack)),
            stamp=put(s.stamp, jnp.where(replaying, old_time, t)),
            delivered=put(s.delivered, ~lost),
            history_time=history_time,
            history=history,
            n_sent=s.n_sent + due.astype(int),
            n_lost=s.n_lost + (due & lost).astype(int),
            bad=bad,
        )

    def receive(self, s: LinkState, t: Array) -> LinkState:
        """Each receiver takes the newest packet arrived by t, if newer than what it holds."""
        # a packet due at t arrives at t: s + delay is rounded, and the instants are k / rate
        ready = s.delivered & (s.arrives <= t + ARRIVAL_TOLERANCE) & (s.sent > s.held_time[None, :])
        newest = jnp.argmax(jnp.where(ready, s.sent, -jnp.inf), axis=0)  # (F,)
        links = jnp.arange(s.held.shape[0])
        take = jnp.any(ready, axis=0)
        return s._replace(
            held=jnp.where(take[:, None], s.content[newest, links], s.held),
            held_time=jnp.where(take, s.sent[newest, links], s.held_time),
            held_false=jnp.where(take[:, None], s.false[newest, links], s.held_false),
            held_stamp=jnp.where(take, s.stamp[newest, links], s.held_stamp),
        )

    def open_windows(self, t: Array, n_links: int) -> tuple[Array, Array]:
        """((F,) a denial-of-service window is open on the link at t, (F,) a replay one)."""
        return self.dos.active(t, n_links)[0], self.replay.active(t, n_links)[0]


def _latest_before(times: Array, values: Array, t: Array) -> tuple[Array, Array]:
    """((F, 3) per link the value whose time is the latest <= t (the oldest kept if none is),
    (F,) that time (0 for the packet of t = 0, which has none)."""
    ok = times <= t[None, :] + 1e-9
    latest = jnp.argmax(jnp.where(ok, times, -jnp.inf), axis=0)
    oldest = jnp.argmin(jnp.where(jnp.isfinite(times), times, jnp.inf), axis=0)
    pick = jnp.where(jnp.any(ok, axis=0), latest, oldest)
    links = jnp.arange(values.shape[1])
    return values[pick, links], jnp.maximum(times[pick, links], 0.0)
