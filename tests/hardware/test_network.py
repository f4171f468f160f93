"""The packet network (network/_channel.py): delay, loss processes, denial of service and
replay, driven directly at 100 Hz (one packet per control period)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from phalanx.network._channel import Network, Windows, no_windows

RATE = 100.0


def _network(n=1, delay=0.0, jitter=0.0, chain=(0.0, 1.0, 0.0, 1.0), every=1, dos=None,
             replay=None, in_flight=64, kept=4):  # fmt: skip
    p_bad, p_good, loss_good, loss_bad = chain
    full = lambda x: jnp.full(n, x, dtype=jnp.float64)  # noqa: E731
    return Network(
        every=jnp.full(n, every), delay=full(delay), jitter=full(jitter), p_bad=full(p_bad),
        p_good=full(p_good), loss_good=full(loss_good), loss_bad=full(loss_bad),
        dos=dos or no_windows(), replay=replay or no_windows(), in_flight=in_flight, kept=kept,
    )  # fmt: skip


def _window(start, end, lag=0.0):
    f = lambda x: jnp.asarray([x], dtype=jnp.float64)  # noqa: E731
    return Windows(jnp.asarray([0]), f(start), f(end), f(lag))


@functools.partial(jax.jit, static_argnums=(1,))
def _run(net: Network, steps: int, key):
    """Leader data (theta, v, omega) = (t, 2t, 3t) sent every period and received at once;
    returns per step (what is held, when it was sent, whether the packet of the step was lost)."""

    def step(s, k):
        t = k / RATE
        clean = jnp.stack([t, 2 * t, 3 * t])[None, :].repeat(s.held.shape[0], 0)
        slot = s.n_sent % net.in_flight
        s = net.send(s, t, jnp.ones_like(s.bad), clean, jnp.zeros_like(clean),
                     jax.random.fold_in(key, k))  # fmt: skip
        lost = ~s.delivered[slot, jnp.arange(s.held.shape[0])]
        s = net.receive(s, t)
        return s, (s.held, s.held_time, lost)

    first = jnp.zeros((net.delay.shape[0], 3))
    _, out = jax.lax.scan(step, net.initial_state(first), jnp.arange(steps))
    return out


KEY = jax.random.PRNGKey(0)


def test_a_delay_of_whole_periods_shifts_a_ramp_by_exactly_the_delay():
    held, _, _ = _run(_network(delay=0.07), 200, KEY)
    t = np.arange(200) / RATE
    np.testing.assert_allclose(np.asarray(held)[7:, 0, 1], 2 * t[:-7], rtol=0, atol=1e-12)
    assert np.all(np.asarray(held)[:7, 0] == 0.0)  # the initial packet until the first arrives


@pytest.mark.parametrize("delay", [0.0123, 0.05, 0.1999])
def test_the_held_packet_is_the_newest_one_arrived(delay: float):
    _, sent, _ = _run(_network(delay=delay), 300, KEY)
    t = np.arange(300) / RATE
    sent = np.asarray(sent)[:, 0]
    arrived = t >= delay - 1e-9
    assert np.all(sent[arrived] + delay <= t[arrived] + 1e-9)
    assert np.all(t[arrived] < sent[arrived] + delay + 1.0 / RATE + 1e-9)


def test_jitter_keeps_arrivals_within_delay_and_delay_plus_jitter():
    _, sent, _ = _run(_network(delay=0.02, jitter=0.05), 2000, KEY)
    t = np.arange(2000) / RATE
    age = t - np.asarray(sent)[:, 0]
    live = t > 0.1
    assert np.all(age[live] >= 0.02 - 1e-9) and np.all(age[live] <= 0.07 + 1.0 / RATE + 1e-9)
    assert age[live].std() > 0.005  # the jitter is there


N = 50_000


def test_bernoulli_loss_has_its_rate():
    """4 standard errors: sqrt(p (1 - p) / N) = 0.002 for p = 0.3."""
    _, _, lost = _run(_network(chain=(0.0, 1.0, 0.3, 1.0)), N, KEY)
    rate = float(np.mean(np.asarray(lost)))
    assert abs(rate - 0.3) < 4 * np.sqrt(0.3 * 0.7 / N)


def _bursts(lost: np.ndarray) -> np.ndarray:
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]


def test_gilbert_elliott_loss_has_its_rate_and_burst_length():
    """rate 0.2, bursts of 4 (r = 1/4, p = r rate / (1 - rate)). The chain's correlation
    (1 - p - r = 0.6875) inflates the rate's variance by (1 + rho) / (1 - rho) = 5.4: a
    standard error of 0.0040; the mean burst's is sqrt(1 - r) / r / sqrt(bursts) = 0.08.
    Both within 5 standard errors."""
    r = 0.25
    p = r * 0.2 / 0.8
    _, _, lost = _run(_network(chain=(p, r, 0.0, 1.0)), N, KEY)
    lost = np.asarray(lost)[:, 0]
    bursts = _bursts(lost)
    rho = 1 - p - r
    assert abs(lost.mean() - 0.2) < 5 * np.sqrt(0.2 * 0.8 / N * (1 + rho) / (1 - rho))
    assert abs(bursts.mean() - 4.0) < 5 * np.sqrt(1 - r) / r / np.sqrt(len(bursts))


def test_the_receiver_holds_the_last_packet_through_losses():
    held, sent, lost = _run(_network(chain=(0.0, 1.0, 0.5, 1.0)), 500, KEY)
    held, sent, lost = (np.asarray(a)[:, 0] for a in (held, sent, lost))
    t = np.arange(500) / RATE
    np.testing.assert_allclose(sent[~lost], t[~lost], rtol=0, atol=1e-12)  # an arrival is taken
    for k in np.nonzero(lost)[0][1:]:
        assert sent[k] == sent[k - 1]  # a lost one leaves the old one in place
    np.testing.assert_allclose(held[:, 1], 2 * sent.clip(min=0), atol=1e-12)


def test_denial_of_service_loses_every_packet_of_its_window():
    _, sent, lost = _run(_network(dos=_window(1.0, 1.5)), 300, KEY)
    t = np.arange(300) / RATE
    sent, lost = np.asarray(sent)[:, 0], np.asarray(lost)[:, 0]
    window = (t >= 1.0 - 1e-9) & (t < 1.5 - 1e-9)
    assert lost[window].all() and not lost[~window].any()
    assert np.all(sent[window] == sent[np.argmax(window) - 1])  # the packet of 0.99 s is held


def test_replay_resends_exactly_the_packet_sent_lag_seconds_earlier():
    net = _network(replay=_window(1.0, 1.5, lag=0.3), kept=40)
    held, _, _ = _run(net, 300, KEY)
    t = np.arange(300) / RATE
    held = np.asarray(held)[:, 0]
    window = (t >= 1.0 - 1e-9) & (t < 1.5 - 1e-9)
    k = np.nonzero(window)[0]
    np.testing.assert_allclose(held[k], np.stack([t[k - 30], 2 * t[k - 30], 3 * t[k - 30]], -1),
                               rtol=0, atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(held[~window, 2], 3 * t[~window], atol=1e-12)
