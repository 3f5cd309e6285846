"""The board client's block shaper: straight streams pass, jittery ones merge, the end is exact."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from ctr_hw_bridge.block_shaping import BlockShaper
from ctr_hw_bridge.bridge import BoardTarget

FEED = 600.0  # mm/min
HALF = {a: 0.5 / 400.0 for a in "XYZ"}


def target(x: float, y: float = 0.0, z: float = 0.0) -> BoardTarget:
    return BoardTarget({"X": x, "Y": y, "Z": z}, FEED, 4, np.array([x, y, z, 0.0, 0.0, 0.0]), HALF)


def xyz(t: BoardTarget) -> np.ndarray:
    return np.array([t.axes[a] for a in "XYZ"])


def stream(shaper: BlockShaper, targets: list[BoardTarget], period: float = 0.01, tail: float = 0.0):
    """Feed targets every `period` with a queue that is never empty; returns (time, goal) sent."""
    sent, end, t = [], {"X": 0.0, "Y": 0.0, "Z": 0.0}, 0.0
    for tg in targets:
        shaper.submit(tg, t)
        g = shaper.goal(end, 0.2, t)
        if g is not None:
            sent.append((t, g))
            end = dict(g.axes)
        t += period
    while t < period * len(targets) + tail:
        g = shaper.goal(end, 0.2, t)
        if g is not None:
            sent.append((t, g))
            end = dict(g.axes)
        t += period
    return sent


def test_a_straight_stream_goes_out_target_by_target():
    shaper = BlockShaper(window=0.1, max_turn=0.1)
    targets = [target(-0.1 * (k + 1)) for k in range(50)]
    sent = stream(shaper, targets)
    assert [g for _, g in sent] == targets
    assert shaper.stats.merged == 0 and shaper.stats.sent_straight == 50


def test_a_target_at_rest_goes_out_at_once_whatever_its_direction():
    shaper = BlockShaper(window=0.1, max_turn=0.1)
    shaper.submit(target(-1.0), 0.0)
    assert shaper.goal({"X": 0.0, "Y": 0.0, "Z": 0.0}, 0.1, 0.0) is not None
    shaper.submit(target(-1.0, 1.0), 0.01)  # turns 45 degrees
    assert shaper.goal({"X": -1.0, "Y": 0.0, "Z": 0.0}, 0.05, 0.01) is None  # held: motion is queued
    g = shaper.goal({"X": -1.0, "Y": 0.0, "Z": 0.0}, 0.0, 0.02)  # the queue ran out: no junction left
    assert g is not None and xyz(g)[1] == 1.0


def test_a_jittering_stream_is_merged_into_means_and_ends_on_the_last_target():
    rng = np.random.default_rng(3)
    shaper = BlockShaper(window=0.1, max_turn=0.1)
    targets = [target(-0.1 * (k + 1), *rng.normal(0.0, 0.2, 2)) for k in range(100)]
    sent = stream(shaper, targets, tail=0.3)
    times = [t for t, _ in sent]
    assert shaper.stats.merged > 50
    assert len(sent) <= 1 + math.ceil(1.0 / 0.1) * 2  # at most about one block per window, not 100
    assert max(np.diff(times)) <= 0.1 + 0.02 + 1e-9  # nothing waits longer than the window (+ a tick)
    pts = np.array([xyz(t) for t in targets])
    for _, g in sent:  # every goal is a mean of consecutive targets: inside their bounding box
        assert np.all(xyz(g) >= pts.min(axis=0) - 1e-12) and np.all(xyz(g) <= pts.max(axis=0) + 1e-12)
        assert np.allclose(g.q[:3], xyz(g))  # the joint vector is merged with the axes
    assert sent[-1][1] is targets[-1]  # the board ends exactly where it was last told
    assert not shaper.pending
    # merged blocks turn less than the raw stream does
    ends = np.array([[0.0, 0.0, 0.0]] + [xyz(g) for _, g in sent])
    d = np.diff(ends, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    turns = np.degrees(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=1), -1, 1)))
    raw = np.diff(np.vstack([[0, 0, 0], pts]), axis=0)
    raw /= np.linalg.norm(raw, axis=1, keepdims=True)
    raw_turns = np.degrees(np.arccos(np.clip(np.sum(raw[1:] * raw[:-1], axis=1), -1, 1)))
    assert np.median(turns) < 0.5 * np.median(raw_turns), (np.median(turns), np.median(raw_turns))


def test_a_jump_goes_out_at_once_and_drops_what_gathered():
    shaper = BlockShaper(window=0.1, max_turn=0.1)
    end = {"X": -1.0, "Y": 0.0, "Z": 0.0}
    shaper.submit(target(-1.0), 0.0)
    shaper.goal({"X": 0.0, "Y": 0.0, "Z": 0.0}, 0.0, 0.0)
    shaper.submit(target(-1.0, 0.3), 0.01)  # a sharp turn: held back
    assert shaper.goal(end, 0.1, 0.01) is None
    far = target(-20.0, 5.0)  # farther than one window of travel (1 mm): a new goal
    shaper.submit(far, 0.02)
    assert shaper.goal(end, 0.1, 0.02) is far


def test_window_zero_sends_every_target_as_it_comes():
    rng = np.random.default_rng(0)
    shaper = BlockShaper(window=0.0)
    targets = [target(-0.1 * (k + 1), *rng.normal(0.0, 0.2, 2)) for k in range(30)]
    assert [g for _, g in stream(shaper, targets)] == targets


@pytest.mark.parametrize("kw", [{"window": -0.1}, {"window": math.nan}, {"max_turn": 4.0}, {"jump": 0.0},
                                {"jump": math.inf}])
def test_bad_settings_are_refused_with_the_reason(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        BlockShaper(**kw)


def test_the_shaped_stream_keeps_the_emulated_board_at_speed():
    """GRBL emulator on a fake clock (bench/grbl_stream_speed.py): 1 mm lead, 0.05 mm jitter."""
    path = Path(__file__).resolve().parents[1] / "bench" / "grbl_stream_speed.py"
    spec = importlib.util.spec_from_file_location("grbl_stream_speed", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    raw = bench.follow_speed(1.0, 0.05, 0.0, window=0.0, seconds=2.5)
    shaped = bench.follow_speed(1.0, 0.05, 0.0, window=0.1, seconds=2.5)
    line = bench.follow_speed(1.0, 0.0, 0.0, window=0.1, seconds=2.5)
    assert raw < 2.0 and shaped > 2.5 * raw, (raw, shaped)
    assert line > 8.0  # a straight stream is not slowed by the shaper
