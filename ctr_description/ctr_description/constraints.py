"""Joint-space constraints of a CTR: feasibility, projection onto the feasible set, uniform sampling.

With exposed lengths l_i = L_i + beta_i (tubes inner -> outer) the translational set is
    lo_i <= l_i <= hi_i                                   (travel limits; beta_i <= 0, l_i >= 0)
    min_tip_gap <= l_i - l_{i+1} <= L_i - L_{i+1} - min_carriage_gap
which is thesis eq. 3.1 (beta_1 <= ... <= beta_n <= 0, 0 < l_n < ... < l_1) generalised to n tubes
with the rig's limits. Rotations are independent: each is either unbounded or clipped to [min, max].
All functions take q of shape (..., 2n) in SI, ordered [beta_1..beta_n, alpha_1..alpha_n]; a robot
on a remote-centre-of-motion base (seed 000, [DDPG-IK] eq. 3) has its four base joints first,
q = [psi, phi, theta, r, beta_1..beta_n, alpha_1..alpha_n], each in a box of its own (a rotation
may be unbounded), independent of the tubes: feasibility, projection (a clip) and sampling
(uniform in the box) treat them apart from the tubes' chain.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba as nb
import numpy as np

from .robot import Robot

FEASIBILITY_TOL = 1e-9  # m / rad: slack of is_feasible for floating-point round-off


@lru_cache(maxsize=128)
def translation_bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, dmin, dmax): tightened exposed-length bounds and tip-difference bounds.

    lo/hi are the exact ranges of each l_i over the feasible set (bound propagation along the
    chain), so a tube-by-tube clip from the outermost inward always stays feasible.
    Raises ValueError when the feasible set is empty.
    """
    lengths = robot.lengths
    lo = np.array([a for a, _ in robot.limits.exposed_length], dtype=float)
    hi = np.array([b for _, b in robot.limits.exposed_length], dtype=float)
    lo = np.maximum(lo, 0.0)
    hi = np.minimum(hi, lengths)
    dmin = np.full(robot.n_tubes - 1, robot.limits.min_tip_gap)
    dmax = lengths[:-1] - lengths[1:] - robot.limits.min_carriage_gap
    n = robot.n_tubes
    for i in range(n - 2, -1, -1):  # outer -> inner
        lo[i] = max(lo[i], lo[i + 1] + dmin[i])
        hi[i] = min(hi[i], hi[i + 1] + dmax[i])
    for i in range(n - 1):  # inner -> outer
        lo[i + 1] = max(lo[i + 1], lo[i] - dmax[i])
        hi[i + 1] = min(hi[i + 1], hi[i] - dmin[i])
    if np.any(lo > hi) or np.any(dmin > dmax):
        raise ValueError(
            f"robot '{robot.name}': the joint constraints admit no configuration "
            f"(exposed-length bounds after propagation lo={lo.tolist()} hi={hi.tolist()})"
        )
    return lo, hi, dmin, dmax


def _rotation_bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([-np.inf if r is None else r[0] for r in robot.limits.rotation])
    hi = np.array([np.inf if r is None else r[1] for r in robot.limits.rotation])
    return lo, hi


def unbounded_rotations(robot: Robot) -> np.ndarray:
    """Which tube rotations have no limits (n_tubes,) bool: those turn the short way round, modulo 2π."""
    lo, hi = _rotation_bounds(robot)
    return ~(np.isfinite(lo) & np.isfinite(hi))


def base_bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the RCM base's joints (4,), +-inf where a rotation is unbounded; (0,) without a base."""
    if robot.rcm is None:
        return np.zeros(0), np.zeros(0)
    lo = np.array([-np.inf if r is None else r[0] for r in robot.rcm.limits])
    hi = np.array([np.inf if r is None else r[1] for r in robot.rcm.limits])
    return lo, hi


@dataclass(frozen=True)
class _Limits:
    """One robot's bounds as read-only arrays, built once (the 100 Hz controllers call project and
    is_feasible several times a tick; rebuilding the bounds cost more than checking them)."""

    n_base: int
    lengths: np.ndarray  # (n,)
    lo: np.ndarray  # tightened exposed-length bounds (n,)
    hi: np.ndarray
    dmin: np.ndarray  # tip-difference bounds (n - 1,)
    dmax: np.ndarray
    rlo: np.ndarray  # rotation bounds (n,), +-inf where unbounded
    rhi: np.ndarray
    blo: np.ndarray  # base bounds (n_base,)
    bhi: np.ndarray


@lru_cache(maxsize=128)
def _limits(robot: Robot) -> _Limits:
    arrays = [robot.lengths, *translation_bounds(robot), *_rotation_bounds(robot), *base_bounds(robot)]
    frozen = []
    for a in arrays:
        a = np.array(a, dtype=np.float64)
        a.setflags(write=False)
        frozen.append(a)
    return _Limits(robot.n_base_joints, *frozen)


def _rows(robot: Robot, q: np.ndarray) -> np.ndarray:
    """q (..., n_joints), a float array, as rows (m, n_joints); ValueError unless its last dimension is the
    robot's joints."""
    if q.ndim == 0 or q.shape[-1] != robot.n_joints:
        what = f"4 base joints + 2 x {robot.n_tubes} tubes" if robot.has_base else f"2 x {robot.n_tubes} tubes"
        raise ValueError(f"q must have last dimension {robot.n_joints} ({what}), got {q.shape}")
    return np.ascontiguousarray(q).reshape(-1, robot.n_joints)


@nb.njit(cache=True)
def _feasible_rows(q, nb_, lengths, lo, hi, dmin, dmax, rlo, rhi, blo, bhi, tol):  # pragma: no cover - numba
    """is_feasible of each row of q (m, nb_ + 2n)."""
    m = q.shape[0]
    n = lengths.shape[0]
    out = np.empty(m, dtype=np.bool_)
    for k in range(m):
        ok = True
        for j in range(q.shape[1]):
            if not np.isfinite(q[k, j]):
                ok = False
        for j in range(nb_):
            x = q[k, j]
            ok = ok and x >= blo[j] - tol and x <= bhi[j] + tol
        for i in range(n):
            ell = q[k, nb_ + i] + lengths[i]
            a = q[k, nb_ + n + i]
            ok = ok and ell >= lo[i] - tol and ell <= hi[i] + tol and a >= rlo[i] - tol and a <= rhi[i] + tol
            if i < n - 1:
                d = ell - (q[k, nb_ + i + 1] + lengths[i + 1])
                ok = ok and d >= dmin[i] - tol and d <= dmax[i] + tol
        out[k] = ok
    return out


def is_feasible(robot: Robot, q: np.ndarray, tol: float = FEASIBILITY_TOL) -> np.ndarray | bool:
    """True where q satisfies every joint constraint (within `tol`); NaN/inf is infeasible."""
    q = np.asarray(q, dtype=float)
    rows = _rows(robot, q)
    b = _limits(robot)
    ok = _feasible_rows(rows, b.n_base, b.lengths, b.lo, b.hi, b.dmin, b.dmax, b.rlo, b.rhi, b.blo, b.bhi,
                        float(tol)).reshape(q.shape[:-1])
    return bool(ok) if ok.ndim == 0 else ok


@nb.njit(cache=True)
def _project_ell(ell, lo, hi, dmin, dmax, iters, tol):  # pragma: no cover - numba
    """Euclidean projection of each row of ell onto the chain polytope (Dykstra), then a repair pass."""
    m, n = ell.shape
    out = np.empty_like(ell)
    x = np.empty(n)
    p = np.empty(n)
    r = np.empty(n)
    s = np.empty(n)
    y = np.empty(n)
    for k in range(m):
        for i in range(n):
            x[i] = ell[k, i]
            p[i] = 0.0
            r[i] = 0.0
            s[i] = 0.0
        for _ in range(iters):
            change = 0.0
            # set 1: box
            for i in range(n):
                y[i] = x[i] + p[i]
                v = min(max(y[i], lo[i]), hi[i])
                p[i] = y[i] - v
                change += abs(v - x[i])
                x[i] = v
            # sets 2 and 3: slabs on disjoint pairs (0,1),(2,3).. then (1,2),(3,4)..
            for parity in range(2):
                inc = r if parity == 0 else s
                for i in range(n):
                    y[i] = x[i] + inc[i]
                for i in range(parity, n - 1, 2):
                    d = y[i] - y[i + 1]
                    dc = min(max(d, dmin[i]), dmax[i])
                    h = 0.5 * (dc - d)
                    a = y[i] + h
                    b = y[i + 1] - h
                    inc[i] = y[i] - a
                    inc[i + 1] = y[i + 1] - b
                    change += abs(a - x[i]) + abs(b - x[i + 1])
                    x[i] = a
                    x[i + 1] = b
            if change < tol:
                break
        # repair: exact feasibility by clipping outer -> inner within the tightened bounds
        x[n - 1] = min(max(x[n - 1], lo[n - 1]), hi[n - 1])
        for i in range(n - 2, -1, -1):
            a = max(lo[i], x[i + 1] + dmin[i])
            b = min(hi[i], x[i + 1] + dmax[i])
            x[i] = min(max(x[i], a), b)
        for i in range(n):
            out[k, i] = x[i]
    return out


def project(robot: Robot, q: np.ndarray, iters: int = 2000) -> np.ndarray:
    """Nearest feasible q in the Euclidean metric on (beta, alpha) separately.

    Translations and rotations are constrained independently, so this is the Euclidean nearest
    point in q (any relative scaling of metres and radians gives the same answer). Translations:
    exact projection onto the chain polytope by Dykstra's algorithm, finished by a clip that makes
    the result feasible to round-off. Rotations: clipped to their limits; unbounded ones untouched
    (not wrapped: on a stepper a wrap would be a real motion). An RCM base's joints are clipped to
    their box (their own nearest point: they share no constraint with the tubes). NaN/inf inputs
    raise ValueError.
    """
    q = np.asarray(q, dtype=float)
    rows = _rows(robot, q)
    if not np.isfinite(rows).all():
        raise ValueError("project: q contains NaN or inf; there is no nearest feasible point")
    b = _limits(robot)
    out = _project_rows(rows, b.n_base, b.lengths, b.lo, b.hi, b.dmin, b.dmax, b.rlo, b.rhi, b.blo, b.bhi,
                        iters, 1e-15)
    return out.reshape(q.shape)


@nb.njit(cache=True)
def _project_rows(q, nb_, lengths, lo, hi, dmin, dmax, rlo, rhi, blo, bhi, iters, tol):  # pragma: no cover
    """project() of each row of q (m, nb_ + 2n): the base and the rotations clipped to their boxes, the
    exposed lengths projected onto the chain polytope (_project_ell)."""
    m = q.shape[0]
    n = lengths.shape[0]
    out = np.empty_like(q)
    ell = np.empty((m, n))
    for k in range(m):
        for j in range(nb_):
            out[k, j] = min(max(q[k, j], blo[j]), bhi[j])
        for i in range(n):
            ell[k, i] = q[k, nb_ + i] + lengths[i]
            out[k, nb_ + n + i] = min(max(q[k, nb_ + n + i], rlo[i]), rhi[i])
    ell = _project_ell(ell, lo, hi, dmin, dmax, iters, tol)
    for k in range(m):
        for i in range(n):
            out[k, nb_ + i] = ell[k, i] - lengths[i]
    return out


def sample(robot: Robot, n: int | tuple[int, ...], rng: np.random.Generator | None = None) -> np.ndarray:
    """n configurations drawn uniformly from the feasible joint set.

    Translations: uniform in the tightened bounding box of the exposed lengths, rejecting the
    (few, thanks to the tightening) that break the chain constraints; batches are oversampled by
    the running acceptance rate so rejection never loops long. Unbounded rotations: uniform on
    [-pi, pi); bounded ones uniform on their range. An RCM base's joints: uniform on their box
    (an unbounded roll on [-pi, pi)), drawn after the tubes' joints so that a robot's tube samples
    do not depend on whether it has a base.
    """
    rng = np.random.default_rng() if rng is None else rng
    shape = (n,) if isinstance(n, (int, np.integer)) else tuple(n)
    total = int(np.prod(shape))
    lo, hi, dmin, dmax = translation_bounds(robot)
    nt = robot.n_tubes
    kept: list[np.ndarray] = []
    have = 0
    accept = 1.0
    while have < total:
        want = total - have
        m = int(min(max(want / max(accept, 1e-3) * 1.2 + 16, 16), 10_000_000))
        ell = lo + (hi - lo) * rng.random((m, nt))
        d = ell[:, :-1] - ell[:, 1:]
        ok = np.all((d >= dmin) & (d <= dmax), axis=1)
        accept = max(ok.mean(), 1e-4)
        good = ell[ok][:want]
        kept.append(good)
        have += len(good)
    ell = np.concatenate(kept)[:total]
    rlo, rhi = _rotation_bounds(robot)
    rlo = np.where(np.isfinite(rlo), rlo, -np.pi)
    rhi = np.where(np.isfinite(rhi), rhi, np.pi)
    alpha = rlo + (rhi - rlo) * rng.random((total, nt))
    blo, bhi = base_bounds(robot)
    blo = np.where(np.isfinite(blo), blo, -np.pi)
    bhi = np.where(np.isfinite(bhi), bhi, np.pi)
    base = blo + (bhi - blo) * rng.random((total, robot.n_base_joints)) if robot.has_base else np.zeros((total, 0))
    q = np.concatenate([base, ell - robot.lengths, alpha], axis=1)
    return q.reshape(*shape, robot.n_joints)
