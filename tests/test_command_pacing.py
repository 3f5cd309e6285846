"""The policy node's command pacing (ctr_policy.command_pacing): new targets at once, standing ones on the
timer, never two commanding ticks closer than 0.9 periods; simulated clocks, no rclpy."""

from __future__ import annotations

import numpy as np
import pytest

from ctr_policy.command_pacing import CommandPacing

T = 0.01


def simulate(target_times, timer_phase: float, compute: float, duration: float = 1.0):
    """Event-driven run of the node's rules: a periodic timer at timer_phase + k T, targets at target_times,
    and the one-shot timer of a deferred target; a tick commands once a target has come, and the node is
    busy for `compute` s. Returns the commanding ticks' starts and each target's latency."""
    import heapq

    pacing = CommandPacing(T)
    events = [(t, "target") for t in target_times] + [(timer_phase + k * T, "timer") for k in range(int(duration / T))]
    heapq.heapify(events)
    busy_until, starts, latency, waiting = -1.0, [], [], []
    while events:
        t, kind = heapq.heappop(events)
        now = max(t, busy_until)  # a callback runs once the node is free
        if kind == "target":
            waiting.append(t)
            wait = pacing.new_target(now)
            go = wait == 0.0
            if not go:
                heapq.heappush(events, (now + wait, "deferred"))
        else:
            go = (pacing.timer(now) if kind == "timer" else pacing.due(now)) and bool(waiting or starts)
        if go:
            starts.append(now)
            busy_until = now + compute
            pacing.commanded(now)
            latency += [busy_until - w for w in waiting]
            waiting = []
    return np.array(starts), np.array(latency)


@pytest.mark.parametrize("phase", np.linspace(0.0, 0.0099, 12))
def test_a_stream_at_the_rate_is_answered_target_by_target_whatever_the_timer_phase(phase):
    targets = 0.0003 + T * np.arange(100)
    starts, latency = simulate(targets, phase, compute=0.004)
    assert latency.max() < 0.0045, latency.max()  # the controller's time, never a period on top
    assert np.diff(starts).min() >= 0.9 * T - 1e-12
    assert len(starts) <= 101


@pytest.mark.parametrize("phase", np.linspace(0.0, 0.0099, 8))
def test_a_jittered_stream_is_not_taken_for_a_standing_target(phase):
    """Targets at the rate, each taken up to 4 ms late (a busy executor): still answered one by one."""
    rng = np.random.default_rng(int(phase * 1e4))
    targets = 0.0003 + T * np.arange(100) + rng.uniform(0.0, 0.004, 100)
    starts, latency = simulate(targets, phase, compute=0.003)
    assert np.percentile(latency, 90) < 0.0045, np.percentile(latency, 90)
    assert np.diff(starts).min() >= 0.9 * T - 1e-12


def test_a_faster_stream_is_capped_at_the_rate():
    starts, latency = simulate(0.0001 + 0.0025 * np.arange(400), 0.005, compute=0.002)  # 400 Hz of targets
    assert np.diff(starts).min() >= 0.9 * T - 1e-12
    assert 95 <= len(starts) <= 112
    assert latency.max() < T + 0.002 + 1e-9  # the newest target waits at most a period


def test_a_standing_target_is_refined_on_the_timer_and_a_slow_stream_fills_in():
    starts, _ = simulate([0.0002], 0.005, compute=0.003)  # one target, then nothing new
    assert len(starts) >= 98 and np.diff(starts).min() >= 0.9 * T - 1e-12
    starts, latency = simulate(0.0002 + np.arange(30) / 30.0, 0.004, compute=0.003)  # a 30 Hz device
    assert len(starts) >= 75 and np.diff(starts).min() >= 0.9 * T - 1e-12
    # between its targets the timer refines; one that comes just after such a tick waits out the spacing
    assert latency.max() <= 0.9 * T + 0.003 + 1e-9


def test_bad_periods_are_refused():
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="period"):
            CommandPacing(bad)
    with pytest.raises(ValueError, match="min_spacing"):
        CommandPacing(T, min_spacing=1.5)
    with pytest.raises(ValueError, match="standing_after"):
        CommandPacing(T, standing_after=0.5)
