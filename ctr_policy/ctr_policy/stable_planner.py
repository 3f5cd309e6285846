"""Joint-space goals the tubes reach without snapping: planning on the exact (Cosserat) model.

On the rig's mechanics a straight move in joint space can cross a fold of the equilibrium branch
(the tubes snap; Gilbert, Hendrick and Webster, "Elastic stability of concentric tube robots: a
stability measure and design test", IEEE T-RO 32(1), 2016, doi:10.1109/TRO.2015.2500422), and
iterative IK on the model costs seconds. `plan_stable_goals` needs neither: its candidates are the
sampled configurations of the robot's reachable workspace (ctr_sim.workspace, on the same model)
whose tips lie nearest the goal, each rotation taken the short way round; it follows every
candidate's straight path on the model in steps of at most the per-step limits, from the branch
the tubes are on, and drops those that lose the branch, jump, or come within `margin` of a fold.
Of the rest, per row, it keeps the one fewest control steps away among those whose branch ends
near the goal (where several stable equilibria share a configuration, the tubes can arrive on
another than the sampled one). On the rig (200 random
start/goal pairs, 16 candidates) every pair had such a path; its goal tip lay 0.5 mm (median) from
the goal, 25 steps (median) away: a refinement on the measured tip finishes from there.

From some starts (tubes wound far round each other) every straight path near the goal folds or ends
on another equilibrium (in ctr-eval's 200 seed-0 targets: one, whose best straight path ended 40 mm
off). Those rows also try routes by way of the aligned tubes (`aligned_routes`): to the aligned tubes
at the candidate's translations, or first aligned where the tubes are and then translated, the tubes
unwound or each turned the short way round, then out to the candidate; each leg is checked from the
branch the one before arrives on. Turning every tube together is a rigid rotation of the robot about
its axis, so the common angle of the aligned tubes is the one fewest steps away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctr_description import Robot
from ctr_sim.stability_guard import SNAP_JUMP
from ctr_sim.workspace import Workspace

WAYPOINTS = 3  # joint waypoints of a plan, its goal last (a shorter plan starts with copies of its start)


@dataclass(frozen=True)
class StablePlan:
    """Per row: the joint goal (N, n_joints), its model tip's distance from the goal (N,) m, the control
    steps to get there (N,), whether a snap-free path was found (N,) bool (else q_goal = q), the
    waypoints the path passes in order (N, WAYPOINTS, n_joints), q_goal last, a straight path's or a
    two-leg one's led by copies of the start q, and the first of them that is not q (N, n_joints):
    q_goal for a straight path, the aligned tubes for one by way of them (`aligned_legs`)."""

    q_goal: np.ndarray
    error: np.ndarray
    steps: np.ndarray
    ok: np.ndarray
    via: np.ndarray
    waypoints: np.ndarray


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles onto [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def candidate_goals(table: Workspace, robot: Robot, q: np.ndarray, goal: np.ndarray,
                    k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k table configurations (N, k, n_joints) with tips nearest each goal (N, 3), rotations moved by
    whole turns to the short way round from q (an unbounded rotation's equilibria repeat every turn),
    and their tips' distances (N, k)."""
    dist, idx = table.tree.query(goal, k=k)
    dist, idx = np.atleast_2d(dist).reshape(len(goal), k), np.atleast_2d(idx).reshape(len(goal), k)
    cand = table.configurations[idx].copy()
    n = robot.n_tubes
    rot = slice(robot.n_joints - n, robot.n_joints)
    unbounded = np.array([r is None for r in robot.limits.rotation])
    here = q[:, None, rot]
    short = here + wrap(cand[..., rot] - here)
    cand[..., rot] = np.where(unbounded, short, cand[..., rot])
    return cand, dist


def aligned_legs(robot: Robot, cand: np.ndarray, q: np.ndarray | None = None,
                 step: np.ndarray | None = None, wrapped: bool = False,
                 grid: int = 129) -> tuple[np.ndarray, np.ndarray]:
    """Two-leg alternatives to the candidates cand (..., n_joints): a waypoint with the candidate's
    translations and every tube turned to one common angle (aligned tubes: a single equilibrium, whatever
    the history), then the candidate with each rotation relative to the stiffest taken the short way
    round from there, the path a cold solve's continuation follows. Where the straight path from the
    tubes' branch folds, or its branch ends elsewhere, this one often does not.

    Without q the common angle is the stiffest tube's at the candidate. With the start q (broadcast
    against cand) and the per-step limits `step`, it is the angle (and the end the whole turn of the
    tubes together) that makes the two legs fewest control steps: turning all tubes together is a rigid
    rotation of the robot about its axis, so neither leg's equilibria or stability depend on it, but
    from wound tubes the stiffest tube's own angle can be turns away (90 steps of a 100-step episode).
    wrapped: each tube is aligned the short way round (whole turns apart: the same tubes' base
    angles, at most half a turn each) instead of unwinding the turns between them; from some wound
    starts only one of the two keeps off the folds."""
    n = robot.n_tubes
    rot = slice(robot.n_joints - n, robot.n_joints)
    ref = int(np.argmax(robot.bending_stiffnesses))
    a = cand[..., rot]
    a_ref = a[..., ref:ref + 1]
    end, via = cand.copy(), cand.copy()
    end[..., rot] = a_ref + wrap(a - a_ref)
    via[..., rot] = a_ref
    if q is None or step is None:
        return via, end
    step = np.asarray(step, dtype=float)
    q = np.broadcast_to(q, cand.shape)
    s_rot = step[rot]
    # the first leg's translation steps bound it from below whatever the angle
    trans = np.max(np.abs(cand[..., :rot.start] - q[..., :rot.start]) / step[:rot.start], axis=-1, initial=0.0)
    best_cost = np.full(cand.shape[:-1], np.inf)
    best_a, best_turn = np.zeros(cand.shape[:-1]), np.zeros(cand.shape[:-1])
    a0, e0 = q[..., rot], end[..., rot]
    # wrapped, a whole turn of the end moves the best common angle with it: no turn to choose
    for turn in ((0.0,) if wrapped else (-2.0 * np.pi, 0.0, 2.0 * np.pi)):
        e = e0 + turn
        lo = e.min(axis=-1) - np.pi if wrapped else np.minimum(a0.min(axis=-1), e.min(axis=-1))
        hi = e.max(axis=-1) + np.pi if wrapped else np.maximum(a0.max(axis=-1), e.max(axis=-1))
        c = lo[..., None] + np.linspace(0.0, 1.0, grid) * (hi - lo)[..., None]  # (..., grid) common angles
        d1 = c[..., None] - a0[..., None, :]
        leg1 = np.max(np.abs(wrap(d1) if wrapped else d1) / s_rot, axis=-1)
        leg2 = np.max(np.abs(e[..., None, :] - c[..., None]) / s_rot, axis=-1)
        cost = np.maximum(leg1, trans[..., None]) + leg2
        k = np.argmin(cost, axis=-1)
        pick = np.take_along_axis(cost, k[..., None], axis=-1)[..., 0]
        better = pick < best_cost
        best_cost = np.where(better, pick, best_cost)
        best_a = np.where(better, np.take_along_axis(c, k[..., None], axis=-1)[..., 0], best_a)
        best_turn = np.where(better, turn, best_turn)
    c = best_a[..., None]
    via[..., rot] = a0 + wrap(c - a0) if wrapped else np.broadcast_to(c, a0.shape)
    # the second leg turns each tube from the aligned tubes as in the unwrapped frame
    end[..., rot] = via[..., rot] + (e0 + best_turn[..., None] - c)
    return via, end


def aligned_routes(robot: Robot, cand: np.ndarray, q: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Routes to the candidates cand (N, C, n_joints) from q (N, n_joints) by way of the aligned tubes
    (`aligned_legs`), as waypoints (N, 4C, WAYPOINTS, n_joints): unwound or wrapped, each straight to
    the aligned tubes at the candidate's translations or first aligned where the tubes are and then
    translated (from wound tubes a move that turns and translates at once can fold where the two apart
    do not)."""
    nt = robot.n_joints - robot.n_tubes
    routes = []
    for wrapped in (False, True):
        v, e = aligned_legs(robot, cand, q[:, None], step, wrapped=wrapped)
        start = np.broadcast_to(q[:, None], cand.shape)
        routes.append(np.stack([start, v, e], axis=2))
        in_place = v.copy()
        in_place[..., :nt] = start[..., :nt]
        routes.append(np.stack([in_place, v, e], axis=2))
    return np.concatenate(routes, axis=1)


def follow_chain(model, q: np.ndarray, waypoints: np.ndarray, step: np.ndarray, margin: float,
                 params: dict[str, np.ndarray] | None = None, uz0: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`follow_paths` leg by leg from q (M, n_joints) through waypoints (M, W, n_joints), each leg from
    the branch the one before arrives on (the first from the branch uz0 (M, n) at q; None: the cold
    solve): whether every leg stays snap-free, the tip where the last ends (M, 3), the twist there and
    at the waypoint before the last (M, n) (to re-check a changed last leg from)."""
    ok = np.ones(len(q), dtype=bool)
    x, uz, before = q, uz0, None
    for w in range(waypoints.shape[1]):
        before = uz
        o, _, tip, uz = follow_paths(model, x, waypoints[:, w], step, margin, uz0=uz, params=params)
        ok &= o
        x = waypoints[:, w]
    return ok, tip, uz, before


def chain_steps(q: np.ndarray, waypoints: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Control steps along q (..., n_joints) -> waypoints (..., W, n_joints), leg by leg."""
    start = np.broadcast_to(q[..., None, :], (*waypoints.shape[:-2], 1, waypoints.shape[-1]))
    legs = np.diff(np.concatenate([start, waypoints], axis=-2), axis=-2)
    return np.sum(np.max(np.abs(legs) / step, axis=-1), axis=-1)


def follow_paths(model, q_from: np.ndarray, q_to: np.ndarray, step: np.ndarray, margin: float,
                 uz0: np.ndarray | None = None,
                 params: dict[str, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Follow M straight joint-space paths q_from -> q_to (M, 2n) on the Cosserat model, each from its
    branch (uz0 (M, n); None: the equilibrium a cold solve finds at q_from), in sub-steps of at most
    `step`: per path, whether it stays on its branch with stability >= margin all the way, the least
    stability met, and the tip (M, 3) where the branch ends (at q_to there can be more than one stable
    equilibrium: the one a cold solve finds need not be the one the tubes arrive at), and its twist
    there (M, n), to follow on from. params: tube parameters per path (Cosserat.solve's, each (M, n)),
    e.g. one plant of an ensemble per path."""
    sub = np.maximum(np.ceil(np.max(np.abs(q_to - q_from) / step, axis=1)), 1.0)
    start = model.solve(q_from, initial_guess=uz0, n_points=None, params=params)
    uz, tip = start.uz0, start.position
    ok = start.converged.copy()
    least = np.where(ok, start.stability, -np.inf)
    for i in range(1, int(sub.max()) + 1):
        live = np.flatnonzero(ok & (i <= sub))
        if live.size == 0:
            break
        x = q_from[live] + (i / sub[live])[:, None] * (q_to[live] - q_from[live])
        s = model.solve(x, initial_guess=uz[live], n_points=None,
                        params=None if params is None else {k: v[live] for k, v in params.items()})
        jump = np.linalg.norm(s.position - tip[live], axis=1) > SNAP_JUMP
        good = s.converged & s.followed & ~jump & (s.stability >= margin)
        ok[live[~good]] = False
        least[live] = np.minimum(least[live], s.stability)
        uz[live], tip[live] = s.uz0, s.position
    return ok, least, tip, uz


def polish_goals(model, robot: Robot, q: np.ndarray, uz: np.ndarray, goal: np.ndarray, step: np.ndarray,
                 margin: float, iters: int = 12, tol: float = 5e-5, damping: float = 1e-4
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Damped least squares on the model from plan ends q (M, n_joints) on their branches uz (M, n)
    towards `goal` (M, 3), each step on the branch, off the folds (stability >= margin) and within the
    constraints, or not taken: a sampled candidate ends where the table has a sample (0.3-2.6 mm from
    goals where it is sparse), and the refinement on the measured tip from there can meet a fold the
    model knows of. Returns the polished q, the twist there and the distance of the tip from the goal."""
    from ctr_description.constraints import project

    q, uz = q.copy(), uz.copy()
    nj = q.shape[1]
    sol = model.solve(q, initial_guess=uz, n_points=None)
    tip = sol.position
    err = np.linalg.norm(goal - tip, axis=1)
    h = 1e-3 * step  # finite differences well inside a step
    for _ in range(iters):
        live = np.flatnonzero(err > tol)
        if live.size == 0:
            break
        m = live.size
        probe = np.repeat(q[live], nj, axis=0).reshape(m, nj, nj) + np.eye(nj)[None] * h[None, None]
        s = model.solve(probe.reshape(-1, nj), initial_guess=np.repeat(uz[live], nj, axis=0), n_points=None)
        J = ((s.position.reshape(m, nj, 3) - tip[live, None]) / h[None, :, None]).transpose(0, 2, 1) * step
        e = goal[live] - tip[live]
        JJt = J @ J.transpose(0, 2, 1) + (damping ** 2) * np.eye(3)[None]
        d = (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, e[..., None]))[..., 0]
        d /= np.maximum(1.0, np.max(np.abs(d), axis=1, keepdims=True))  # at most one step per joint
        q_new = project(robot, q[live] + d * step)
        t = model.solve(q_new, initial_guess=uz[live], n_points=None)
        e_new = np.linalg.norm(goal[live] - t.position, axis=1)
        good = (t.converged & t.followed & (t.stability >= margin) & (e_new < err[live])
                & (np.linalg.norm(t.position - tip[live], axis=1) <= SNAP_JUMP))
        if not good.any():
            break
        g = live[good]
        q[g], uz[g], tip[g], err[g] = q_new[good], t.uz0[good], t.position[good], e_new[good]
    return q, uz, err


def plan_stable_goals(model, robot: Robot, q: np.ndarray, goal: np.ndarray, step: np.ndarray,
                      table: Workspace, margin: float = 0.1, candidates: int = 16,
                      tolerance: float = 2e-3, ensemble: dict[str, np.ndarray] | None = None,
                      two_leg: bool = True, polish: bool = True, twists: np.ndarray | None = None) -> StablePlan:
    """Snap-free joint goals for tips `goal` (N, 3) from configurations q (N, n_joints) (see the module
    docstring); step: per-step limits (n_joints,), which count the steps and size the path checks;
    tolerance: how much farther from the goal than the nearest arrival a quicker path may end;
    ensemble: tube parameters of K plants (Cosserat.solve's keys, each (K, n), the first the nominal
    one, e.g. StabilityGuard's): a path must stay off the folds of all of them; it ends where the first
    plant's branch ends. two_leg: where no straight path ends within `tolerance` of the goal, try the
    candidates by way of the aligned tubes too (`aligned_routes`; robots with unbounded rotations).
    polish: the chosen end is moved nearer the goal on the model (`polish_goals`; one plant only) and
    kept if its path is still snap-free. twists (N, n): the branch each row's tubes are on (u_z(0),
    e.g. `tip_estimator.BranchTip.twists`), where every path is followed from; None: the cold solve
    at q, which after a wound move can be another equilibrium, so that a path checked from it crosses
    the tubes' own fold (a guard on the real branch then holds it)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    goal = np.atleast_2d(np.asarray(goal, dtype=float))
    N, nj = q.shape
    step = np.asarray(step, dtype=float)
    cand, _ = candidate_goals(table, robot, q, goal, candidates)
    starts = np.repeat(q, candidates, axis=0)
    ends = cand.reshape(-1, nj)
    K = 1 if ensemble is None else len(next(iter(ensemble.values())))
    params = None
    if K > 1:
        starts, ends = np.repeat(starts, K, axis=0), np.repeat(ends, K, axis=0)
        params = {k: np.tile(v, (N * candidates, 1)) for k, v in ensemble.items()}
    tw = None if twists is None else np.repeat(np.asarray(twists, dtype=float), candidates * K, axis=0)
    ok, _, tip, _ = follow_paths(model, starts, ends, step, margin, uz0=tw, params=params)
    ok = ok.reshape(N, candidates, K).all(axis=2)
    dist = np.linalg.norm(tip.reshape(N, candidates, K, 3)[:, :, 0] - goal[:, None], axis=2)
    steps = np.max(np.abs(cand - q[:, None]) / step, axis=2)
    wps = np.repeat(q[:, None, None], candidates, axis=1).repeat(WAYPOINTS, axis=2)
    wps[:, :, -1] = cand
    # rows no straight path brings within `tolerance`: the candidates by way of the aligned tubes too
    far = np.flatnonzero(np.min(np.where(ok, dist, np.inf), axis=1) > tolerance)
    if two_leg and far.size and all(r is None for r in robot.limits.rotation):
        routes = aligned_routes(robot, cand[far], q[far], step)  # (F, R, WAYPOINTS, nj)
        R = routes.shape[1]
        start2 = np.repeat(q[far], R * K, axis=0)
        w2 = np.repeat(routes.reshape(-1, WAYPOINTS, nj), K, axis=0)
        p2 = None if params is None else {k: np.tile(v[:K], (len(start2) // K, 1)) for k, v in params.items()}
        tw2 = None if twists is None else np.repeat(np.asarray(twists, dtype=float)[far], R * K, axis=0)
        ok2, tip2, _, _ = follow_chain(model, start2, w2, step, margin, params=p2, uz0=tw2)
        ok2 = ok2.reshape(len(far), R, K).all(axis=2)
        dist2 = np.linalg.norm(tip2.reshape(len(far), R, K, 3)[:, :, 0] - goal[far, None], axis=2)
        wps = np.concatenate([wps, np.repeat(wps[:, :1], R, axis=1)], axis=1)
        wps[far, candidates:] = routes
        ok = np.concatenate([ok, np.zeros((N, R), dtype=bool)], axis=1)
        ok[far, candidates:] = ok2
        dist = np.concatenate([dist, np.full((N, R), np.inf)], axis=1)
        dist[far, candidates:] = dist2
        steps = np.concatenate([steps, np.zeros((N, R))], axis=1)
        steps[far, candidates:] = chain_steps(q[far, None], routes, step)
    # the fewest steps among the paths that arrive near the goal (within the nearest arrival + tolerance)
    near = ok & (dist <= np.min(np.where(ok, dist, np.inf), axis=1, keepdims=True) + tolerance)
    cost = np.where(near, steps, np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(N)
    found = ok.any(axis=1)
    wps = np.where(found[:, None, None], wps[rows, best], q[:, None])
    error = np.where(found, dist[rows, best], np.inf)
    n_steps = np.where(found, steps[rows, best], 0.0)
    if polish and K == 1:
        # the chosen path again, to its end's branch; its end polished on the model, the last leg re-checked
        f = np.flatnonzero(found & (error > 5e-5))
        if f.size:
            ok1, _, uz_end, uz_before = follow_chain(model, q[f], wps[f], step, margin,
                                                     uz0=None if twists is None else np.asarray(twists)[f])
            qp, _, ep = polish_goals(model, robot, wps[f, -1], uz_end, goal[f], step, margin)
            okp, _, tipp, _ = follow_paths(model, wps[f, -2], qp, step, margin, uz0=uz_before)
            better = ok1 & okp & (np.linalg.norm(tipp - goal[f], axis=1) < error[f]) & (ep < error[f])
            b = f[better]
            wps[b, -1] = qp[better]
            error[b] = np.linalg.norm(tipp[better] - goal[b], axis=1)
            n_steps[b] = chain_steps(q[b], wps[b], step)
    q_goal = wps[:, -1].copy()
    # the first waypoint the path moves to
    moved = np.any(wps != q[:, None], axis=2)
    first = np.where(moved.any(axis=1), np.argmax(moved, axis=1), WAYPOINTS - 1)
    return StablePlan(q_goal, error, n_steps, found, wps[rows, first].copy(), wps)
