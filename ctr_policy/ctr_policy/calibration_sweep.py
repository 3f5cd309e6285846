"""A calibration sweep: poses the robot visits before it tracks, so that its tubes can be fitted first.

Online calibration (ctr_policy.online_calibration) fits the tubes to the poses the robot happens to
pass through. A teleoperated path passes through few (a circle is one loop of poses), and until the
first fit every move is planned on the datasheet tubes, whose folds are not the plant's: over DDS on
the ±20 % Cosserat plant 1002 the circle lost the path near a fold the description puts elsewhere
(docs/plant_and_model.md, "Over DDS on plants that differ"). A sweep instead visits seeded poses
spread over the joint constraints, with the tubes' relative rotations within `max_relative`: near
aligned tubes have one equilibrium that moves smoothly with the tube parameters (the fit's basin,
OnlineCalibration.fit), and moderately wound ones make the torsional stiffnesses observable. Every
move between two poses is the one the robot makes (each joint at most its per-step limit per
command, rotations the short way) and is checked, before the sweep starts, to stay stable with a
margin on an ensemble of plants ±20 % off the description: it must not snap the unknown plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctr_description import Robot, constraints
from ctr_sim.stability_guard import StabilityGuard


class SweepError(RuntimeError):
    """No sweep could be planned (what blocked it is in the message)."""


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def goal_near(robot: Robot, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """goal (..., n_joints) with its unbounded rotations moved by whole turns next to q's: the first such
    tube the short way round, the others so that their rotations relative to it change by at most π.

    The model takes relative rotations as the joints read them (unwrapped): a sweep that turned each
    tube the short way on its own could wind one a whole turn against another, through the rotations
    where tubes snap; with this, the relative rotations move monotonically between q's and goal's."""
    q = np.asarray(q, dtype=float)
    g = np.array(goal, dtype=float, copy=True)
    a = robot.n_base_joints + robot.n_tubes + np.flatnonzero(constraints.unbounded_rotations(robot))
    if a.size:
        g[..., a[0]] = q[..., a[0]] + _wrap(g[..., a[0]] - q[..., a[0]])
        for i in a[1:]:
            rel_q, rel_g = q[..., i] - q[..., a[0]], g[..., i] - g[..., a[0]]
            g[..., i] = g[..., a[0]] + rel_q + _wrap(rel_g - rel_q)
    return g


def step_toward(robot: Robot, q: np.ndarray, goal: np.ndarray, step: np.ndarray) -> np.ndarray:
    """One command from q along the straight joint-space line to goal (..., n_joints; rotations as
    goal_near places them), as far as the per-step limits let every joint go, projected onto the
    constraints. A straight line is the same path at any step (GRBL's G1 moves on it too), so a move
    checked in coarse steps is the move the robot makes in fine ones."""
    q = np.asarray(q, dtype=float)
    d = goal_near(robot, q, goal) - q
    scale = np.min(np.where(np.abs(d) > 0, step / np.maximum(np.abs(d), 1e-300), np.inf), axis=-1)
    return constraints.project(robot, q + np.minimum(scale, 1.0)[..., None] * d)


def move_time(robot: Robot, q: np.ndarray, goal: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Seconds (...,) of the straight move from q to goal with each joint at most at `speed` (n_joints,)."""
    return np.max(np.abs(goal_near(robot, q, goal) - q) / speed, axis=-1)


def _arrived(robot: Robot, q: np.ndarray, goal: np.ndarray, step: np.ndarray, reach: float) -> np.ndarray:
    """Whether each row of q is within `reach` per-step limits of its goal, joint by joint (...,) bool."""
    return np.all(np.abs(goal_near(robot, q, goal) - q) <= reach * step, axis=-1)


def relative_rotation(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The largest rotation of one tube relative to another (rad, wrapped to [0, π]) per row (...,)."""
    nb, n = robot.n_base_joints, robot.n_tubes
    a = np.asarray(q, dtype=float)[..., nb + n:nb + 2 * n]
    d = a[..., :, None] - a[..., None, :]
    return np.max(np.abs((d + np.pi) % (2 * np.pi) - np.pi), axis=(-2, -1))


@dataclass(frozen=True)
class SweepPlan:
    """The poses to visit in order (W, n_joints), from where; the seconds the whole sweep takes at the
    speeds it was planned for, and the least stability measure along it over the ensemble it was
    checked on (with `margin`)."""

    start: np.ndarray
    poses: np.ndarray
    seconds: float
    stability: float
    ensemble: int
    margin: float


def candidate_poses(robot: Robot, start: np.ndarray, n: int, max_relative: float,
                    rng: np.random.Generator) -> np.ndarray:
    """n feasible poses (n, n_joints): translations uniform over the constraints, the innermost tube's
    rotation uniform, the others within ±max_relative of it; an RCM base stays where it is at start."""
    nb, nt = robot.n_base_joints, robot.n_tubes
    q = constraints.sample(robot, n, rng)
    q[:, :nb] = start[:nb]
    a0 = q[:, nb + nt]
    for i in range(1, nt):
        q[:, nb + nt + i] = a0 + rng.uniform(-max_relative, max_relative, n)
    q = constraints.project(robot, q)
    return q[relative_rotation(robot, q) <= max_relative + 1e-9]


def simulate_moves(robot: Robot, start: np.ndarray, goals: np.ndarray, step: np.ndarray, guard: StabilityGuard,
                   max_commands: int, reach: float = 0.25) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The robot's moves from start to each goal (M, n_joints) at the per-step limits, every command
    checked by `guard` (cold at start). Returns, per goal: whether the whole move passed (M,) bool,
    the commands it took (M,), and the least stability measure along it (M,)."""
    M = len(goals)
    q = np.repeat(np.asarray(start, dtype=float)[None], M, axis=0)
    guard.reset()
    ok = np.ones(M, dtype=bool)
    commands = np.zeros(M, dtype=int)
    least = np.full(M, np.inf)
    for _ in range(max_commands):
        moving = ok & ~_arrived(robot, q, goals, step, reach)
        if not moving.any():
            break
        nxt = np.where(moving[:, None], step_toward(robot, q, goals, step), q)
        frac, stab, _ = guard.fractions(q, nxt)
        least = np.minimum(least, np.where(moving, stab, np.inf))
        ok &= ~(moving & (frac < 1.0))
        commands += moving & ok
        q = np.where(ok[:, None], nxt, q)
    ok &= _arrived(robot, q, goals, step, reach)
    return ok, commands, least


def plan_sweep(robot: Robot, start: np.ndarray, step: np.ndarray, poses: int = 20, max_relative: float = 1.5,
               margin: float = 0.1, ensemble: int = 8, candidates: int = 12, speed: np.ndarray | None = None,
               max_commands: int = 400, seed: int = 0) -> SweepPlan:
    """`poses` poses from `start`, each move snap-free with `margin` on `ensemble` plants (the
    description and ensemble - 1 seeded ones ±20 % off; StabilityGuard), checked every `step` (the
    guard's resolution, n_joints). Each is the quickest to reach at `speed` (n_joints; default: one
    step per second) of `candidates` fresh seeded ones that pass; SweepError if not even the first
    move can be made safely. max_commands bounds one move, in steps."""
    if poses < 1 or candidates < 1 or max_commands < 1:
        raise ValueError(f"poses, candidates and max_commands must be >= 1, got {poses}, {candidates}, {max_commands}")
    if not (np.isfinite(max_relative) and 0.0 < max_relative <= np.pi / 2):
        # up to π/2, the relative rotations between two poses change by less than π (goal_near)
        raise ValueError(f"max_relative must be in (0, π/2] rad, got {max_relative!r}")
    step = np.asarray(step, dtype=float)
    if step.shape != (robot.n_joints,) or not np.all(step > 0):
        raise ValueError(f"step must be {robot.n_joints} positive per-step limits, got {step!r}")
    speed = step if speed is None else np.asarray(speed, dtype=float)
    start = constraints.project(robot, np.asarray(start, dtype=float))
    rng = np.random.default_rng(seed)
    guard = StabilityGuard(robot, margin, ensemble=ensemble)
    chain, total, least = [], 0.0, np.inf
    q = start
    failures = 0
    while len(chain) < poses and failures < 3:
        goals = candidate_poses(robot, q, candidates, max_relative, rng)
        ok, _, stab = simulate_moves(robot, q, goals, step, guard, max_commands)
        if not ok.any():
            failures += 1  # no candidate from here: try a fresh draw, then end the sweep where it is
            continue
        t = np.where(ok, move_time(robot, q, goals, speed), np.inf)
        k = int(np.argmin(t))
        chain.append(goals[k])
        total += float(t[k])
        least = min(least, float(stab[k]))
        q = goals[k]
    if not chain:
        raise SweepError(f"no snap-free move (margin {margin:g} on {ensemble} plants) from the current configuration "
                         f"to any of {3 * candidates} calibration poses with relative rotations within "
                         f"{max_relative:g} rad: move the robot nearer aligned tubes first")
    return SweepPlan(start, np.array(chain), total, least, int(ensemble), float(margin))


class SweepRun:
    """Commands through a plan's poses: a point `lead` (n_joints) ahead of the measured joints on the
    line towards the current pose, the next pose once the joints are within `reach` (n_joints;
    default a quarter of lead) of it.

    A lead of a few tenths of a second of the robot's speed keeps it moving at that speed however
    late its joint readings come (a rig's board reports its position some 0.1 s late: a command one
    control period ahead of such a reading would crawl). A pose the node's guard holds for `patience`
    ticks is skipped (the plant is not where the plan thought); `skipped` counts those. A pose within
    `lead` that the joints rest short of for `settle` ticks counts as reached where they stopped (a
    rig's bridge keeps each carriage clear of its limit switch, fractions of a millimetre inside the
    description's limits); `short` counts those."""

    def __init__(self, robot: Robot, plan: SweepPlan, lead: np.ndarray, reach: np.ndarray | None = None,
                 patience: int = 50, settle: int = 50):
        self.robot, self.plan, self.lead = robot, plan, np.asarray(lead, dtype=float)
        self.reach = 0.25 * self.lead if reach is None else np.asarray(reach, dtype=float)
        self.patience, self.settle = patience, settle
        self.index = 0
        self.skipped = 0
        self.short = 0
        self._held = 0
        self._rest: tuple[np.ndarray, int] | None = None  # where the joints came to rest, and for how many ticks

    @property
    def done(self) -> bool:
        return self.index >= len(self.plan.poses)

    def command(self, q: np.ndarray) -> np.ndarray | None:
        """The next command from the measured joints q (None: the sweep is over)."""
        q = np.asarray(q, dtype=float)
        anchor, ticks = self._rest if self._rest is not None else (q, -1)
        self._rest = (anchor, ticks + 1) if np.all(np.abs(q - anchor) <= self.reach) else (q, 0)
        while not self.done and _arrived(self.robot, q, self.plan.poses[self.index], self.reach, 1.0):
            self.index += 1
            self._held = 0
        if (not self.done and self._rest[1] >= self.settle
                and _arrived(self.robot, q, self.plan.poses[self.index], self.lead, 1.0)):
            self.index += 1  # at rest short of a pose it was commanded to: as near as the robot goes
            self.short += 1
            self._held, self._rest = 0, None
        if self.done:
            return None
        return step_toward(self.robot, q, self.plan.poses[self.index], self.lead)

    def sent(self, fraction: float = 1.0) -> None:
        """How much of the last command the guard let through (1: all); a pose held (0) for `patience`
        ticks in a row is skipped."""
        self._held = self._held + 1 if fraction == 0.0 else 0
        if self._held >= self.patience and not self.done:
            self.index += 1
            self.skipped += 1
            self._held = 0


def run_commands(robot: Robot, plan: SweepPlan, step: np.ndarray, max_commands: int = 100_000) -> np.ndarray:
    """The commands (m, n_joints) that run `plan` from its start on a robot that reaches each at once."""
    run, q, out = SweepRun(robot, plan, step), plan.start, []
    while (c := run.command(q)) is not None and len(out) < max_commands:
        out.append(c)
        q = c
    return np.array(out).reshape(-1, robot.n_joints)


def sweep_commands(robot: Robot, step: np.ndarray, poses: int = 20, max_relative: float = 1.5,
                   seed: int = 0) -> tuple[SweepPlan, np.ndarray]:
    """The sweep planned from `robot`'s home pose (plan_sweep) and the commands (m, n_joints) that run it."""
    start = constraints.project(robot, robot.home_configuration)
    plan = plan_sweep(robot, start, step, poses, max_relative, seed=seed)
    return plan, run_commands(robot, plan, step)


def calibrate_by_sweep(robot: Robot, model: str, plant_robot: Robot, plant_model: str, step: np.ndarray,
                       poses: int = 20, tip_noise: float = 0.0, joint_noise: np.ndarray | None = None,
                       seed: int = 0, max_relative: float = 1.5,
                       sweep: tuple[SweepPlan, np.ndarray] | None = None) -> tuple[Robot | None, dict]:
    """A calibration sweep planned on `robot` and run on a simulated plant (its tubes `plant_robot`,
    solved with `plant_model`, its tip and joints read with Gaussian noise), then the tubes fitted to
    what was measured (OnlineCalibration); max_relative as plan_sweep's; sweep: sweep_commands' plan and
    commands where the caller has them (None: planned here). Returns the fitted robot (None:
    the fit was not better than the description by OnlineCalibration.min_gain, or failed) and a report
    of the sweep and the fit."""
    from ctr_sim.kinematics import make_model

    from .online_calibration import OnlineCalibration

    plan, commands = sweep_commands(robot, step, poses, max_relative, seed) if sweep is None else sweep
    rng = np.random.default_rng(seed + 1)
    plant = make_model(plant_model, plant_robot)
    # one command after another, as the tubes move: a batch would solve each pose cold, and where the tubes
    # have two equilibria (the end of seed 0's sweep on plant 1002) take another than the one they are on
    tips = np.array([plant.tip_position(c[None])[0] for c in commands]).reshape(-1, 3)
    tips = tips + rng.normal(0.0, tip_noise, (len(commands), 3))
    q_read = commands + (0.0 if joint_noise is None else rng.normal(0.0, 1.0, commands.shape) * joint_noise)
    cal = OnlineCalibration(robot, model, seed=seed)
    cal.add(q_read, tips)
    r, msg = cal.fit(seed=seed)
    report = {"poses": len(plan.poses), "commands": len(commands), "samples": cal.n_samples,
              "least_stability": plan.stability, "message": msg}
    if r is None:
        return None, {**report, "adopted": False}
    adopted = cal.worth_adopting(r)
    report.update(adopted=adopted, median_nominal_m=cal.median_error(robot, r.test),
                  median_fitted_m=cal.median_error(r.robot, r.test))
    return (r.robot if adopted else None), report
