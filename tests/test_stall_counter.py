"""StallCounter: the per-row progress count both the refinement and the hybrid decide from."""

import numpy as np
import pytest

from ctr_policy.stall_counter import StallCounter


def test_counts_calls_without_progress_and_restarts_on_progress_or_a_new_goal():
    c = StallCounter(goal_jump=2e-3, tolerance=1e-5)
    goal = np.zeros((3, 3))
    c.update(goal, np.array([5e-3, 5e-3, 5e-3]))
    for _ in range(3):
        c.update(goal, np.array([5e-3, 4e-3, 5e-3]))
    # row 0 never improved; row 1 improved once (then stood still); row 2 too
    assert c.since.tolist() == [4, 2, 4]
    moved = goal.copy()
    moved[0, 0] = 1e-3  # within goal_jump: the same goal
    moved[2, 0] = 3e-3  # a new goal
    new = c.update(moved, np.array([5e-3, 4e-3, 9e-3]))
    assert new.tolist() == [False, False, True]
    assert c.since.tolist() == [5, 3, 0] and c.best[2] == 9e-3


def test_progress_below_the_tolerance_is_no_progress():
    c = StallCounter(tolerance=1e-5)
    goal = np.zeros((1, 3))
    c.update(goal, np.array([1e-3]))
    c.update(goal, np.array([1e-3 - 5e-6]))
    assert c.since[0] == 2
    c.update(goal, np.array([1e-3 - 2e-5]))
    assert c.since[0] == 0


def test_any_move_is_a_new_goal_by_default_and_restart_and_reset():
    c = StallCounter()
    goal = np.zeros((2, 3))
    c.update(goal, np.array([1.0, 1.0]))
    c.update(goal, np.array([1.0, 1.0]))
    assert c.update(goal + np.array([[1e-9, 0, 0], [0, 0, 0]]), np.array([1.0, 1.0])).tolist() == [True, False]
    c.restart(np.array([1]), np.array([0.0, 0.5]))
    assert c.since.tolist() == [0, 0] and c.best[1] == 0.5
    assert c.tracks(goal) and not c.tracks(np.zeros((3, 3)))
    c.reset()
    assert not c.tracks(goal)


def test_a_new_batch_size_starts_afresh():
    c = StallCounter()
    c.update(np.zeros((2, 3)), np.array([1.0, 1.0]))
    c.update(np.zeros((4, 3)), np.ones(4))
    assert c.since.shape == (4,) and c.since.tolist() == [1, 1, 1, 1]


@pytest.mark.parametrize("kwargs", [{"goal_jump": -1.0}, {"tolerance": -1e-6}])
def test_negative_thresholds_are_refused(kwargs):
    with pytest.raises(ValueError, match="must be >= 0"):
        StallCounter(**kwargs)
