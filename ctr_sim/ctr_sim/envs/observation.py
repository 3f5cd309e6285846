"""The reach observation, defined once: joint features, goal-error features and the tolerance feature.

`ObservationSpec` names which observation a policy was trained on (it is read from the policy's
config, so a consumer keys on it, never on the observation size). The features are computed by
one numba kernel per state, `observe_row`, which the batched environment loops over and the
compiled control loop (ctr_policy.fast_inference) calls inline, so both see the same numbers.
Joint features follow [Thesis] eq. 3.5 (keys: ctr_sim.sources). A robot on an RCM base ([DDPG-IK]
eq. 1-4: the state carries every joint) has N_BASE_FEATURES base features first: ψ and φ, and r,
mapped linearly from their limits onto [-1, 1], and (cos θ, sin θ) for the roll, which may be
unbounded; with `roll_limit_feature` a sixth, θ mapped linearly from its limits (0 for an unbounded
roll), shows where a bounded roll stops: (cos θ, sin θ) are the same at -π and +π, so a policy
without it cannot tell which way round it may turn. The tubes' features follow as without a base
(the kernels see q[..., 4:]); the compiled one-state path (fast_inference) prepends the same base
features.

With `branch_features` (Cosserat model only) n_branch_features(n) = 1 + n features of the elastic
equilibrium the tubes are on follow the tolerance: asinh of its stability measure (Gilbert, Hendrick
and Webster, "Elastic stability of concentric tube robots: a stability measure and design test",
IEEE T-RO 32(1), 2016, doi:10.1109/TRO.2015.2500422; small near a fold, where the tubes snap) and
each tube's base twist u_z(0) over TWIST_SCALE, which names the branch: joints and tip alone do not
(one q has several equilibria on the rig). The plant gives them in training; a deployed policy gets
them from its model following the branch (ctr_policy.tip_estimator.BranchTip).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from ctr_description import Robot
from ctr_description.constraints import base_bounds, translation_bounds

JOINT_REPRESENTATIONS = ("proprioceptive", "egocentric")
GOAL_FEATURES = ("norm", "vector")
N_BASE_FEATURES = 5  # lin(ψ), lin(φ), cos θ, sin θ, lin(r); + lin(θ) with roll_limit_feature
TWIST_SCALE = 10.0  # 1/m: base twists of the rig's tubes reach about 13 1/m


@dataclass(frozen=True)
class ObservationSpec:
    """Which observation: joint representation, goal features, error scale, flat or goal-conditioned (HER)."""

    joint_representation: str = "proprioceptive"  # or egocentric (relative to the next inner tube)
    goal_features: str = "norm"  # norm: |e| only (eq. 3.5); vector: e/s, e/|e|, log10(|e|/1 mm)/2
    error_scale: float = 0.05  # m; error features are divided by this
    goal_conditioned: bool = False  # Dict observation (observation, achieved_goal, desired_goal) for HER
    roll_limit_feature: bool = False  # a robot on an RCM base also observes its roll linearly over its limits
    branch_features: bool = False  # the equilibrium's stability and twists last (Cosserat; see the module)

    def __post_init__(self) -> None:
        if self.joint_representation not in JOINT_REPRESENTATIONS:
            raise ValueError(f"joint_representation must be one of {JOINT_REPRESENTATIONS}, "
                             f"got {self.joint_representation!r}")
        if self.goal_features not in GOAL_FEATURES:
            raise ValueError(f"goal_features must be one of {GOAL_FEATURES}, got {self.goal_features!r}")

    @classmethod
    def from_config(cls, env: dict[str, Any], goal_conditioned: bool = False) -> ObservationSpec:
        """The spec of a training config's env section (defaults as ReachConfig's)."""
        return cls(env.get("joint_representation", cls.joint_representation),
                   env.get("goal_features", cls.goal_features),
                   float(env.get("error_scale", cls.error_scale)), goal_conditioned,
                   bool(env.get("roll_limit_feature", cls.roll_limit_feature)),
                   bool(env.get("branch_features", cls.branch_features)))

    def n_base_features(self, n_base_joints: int) -> int:
        """Base features before the tubes' (0 without a base)."""
        return (N_BASE_FEATURES + int(self.roll_limit_feature)) if n_base_joints else 0

    @property
    def egocentric(self) -> bool:
        return self.joint_representation == "egocentric"

    @property
    def vector(self) -> bool:
        return self.goal_features == "vector"

    def size(self, n_tubes: int) -> int:
        """Length of the flat observation for n tubes."""
        branch = n_branch_features(n_tubes) if self.branch_features else 0
        return 3 * n_tubes + (7 if self.vector else 1) + 1 + branch

    def tolerance_feature(self, tolerance: float) -> float:
        """The tolerance δ as a feature: log10(δ/1 mm)/2 (vector mode) or δ/s."""
        return math.log10(tolerance / 1e-3) / 2.0 if self.vector else tolerance / self.error_scale


@dataclass(frozen=True)
class JointScaling:
    """Per-tube offset and span that map the linear joint feature onto [-1, 1] (from the robot's bounds)."""

    lengths: np.ndarray  # (n,) tube lengths L_i
    lin_lo: np.ndarray  # (n,) offset of the linear feature
    lin_span: np.ndarray  # (n,) span, >= 1e-12

    @classmethod
    def for_robot(cls, robot: Robot, spec: ObservationSpec) -> JointScaling:
        """Exposed lengths over their range (proprioceptive), or tube 1's and the tip gaps (egocentric)."""
        lo, hi, dmin, dmax = translation_bounds(robot.distal())
        if spec.egocentric:
            dmax = np.minimum(dmax, hi[:-1] - lo[1:])
            offs = np.concatenate([lo[:1], dmin])
            span = np.concatenate([[max(hi[0] - lo[0], 1e-12)], np.maximum(dmax - dmin, 1e-12)])
        else:
            offs, span = lo, np.maximum(hi - lo, 1e-12)
        f = np.float64
        return cls(robot.lengths.astype(f), np.ascontiguousarray(offs, dtype=f), np.ascontiguousarray(span, dtype=f))


@nb.njit(cache=True)
def joint_row(out, q, lengths, lin_lo, lin_span, egocentric):  # pragma: no cover - numba
    """γ_i = (cos α_i, sin α_i, linear feature) per tube into out[:3n] (relative to tube i-1 if egocentric)."""
    nt = lengths.shape[0]
    for i in range(nt):
        ell = q[i] + lengths[i]
        if egocentric and i > 0:
            ang = q[nt + i] - q[nt + i - 1]
            x = (q[i - 1] + lengths[i - 1]) - ell
        else:
            ang = q[nt + i]
            x = ell
        out[3 * i] = math.cos(ang)
        out[3 * i + 1] = math.sin(ang)
        out[3 * i + 2] = 2.0 * (x - lin_lo[i]) / lin_span[i] - 1.0


@nb.njit(cache=True)
def observe_row(out, q, tip, goal, lengths, lin_lo, lin_span, egocentric, vector, error_scale,
                tol_feature):  # pragma: no cover - numba
    """One flat observation (float64) into out: joint features, error features (from tip to goal), tolerance."""
    nt = lengths.shape[0]
    joint_row(out, q, lengths, lin_lo, lin_span, egocentric)
    e0, e1, e2 = goal[0] - tip[0], goal[1] - tip[1], goal[2] - tip[2]
    norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    k = 3 * nt
    if vector:
        out[k], out[k + 1], out[k + 2] = e0 / error_scale, e1 / error_scale, e2 / error_scale
        out[k + 3], out[k + 4], out[k + 5] = e0 / (norm + 1e-5), e1 / (norm + 1e-5), e2 / (norm + 1e-5)
        out[k + 6] = math.log10(max(norm, 1e-6) / 1e-3) / 2.0
        out[k + 7] = tol_feature
    else:
        out[k] = norm / error_scale
        out[k + 1] = tol_feature


@nb.njit(cache=True)
def _observe_batch(out, q, tip, goal, lengths, lin_lo, lin_span, egocentric, vector, error_scale,
                   tol_feature):  # pragma: no cover - numba
    row = np.empty(out.shape[1])
    for n in range(q.shape[0]):
        observe_row(row, q[n], tip[n], goal[n], lengths, lin_lo, lin_span, egocentric, vector, error_scale,
                    tol_feature)
        for j in range(row.shape[0]):
            out[n, j] = np.float32(row[j])


@nb.njit(cache=True)
def _joints_batch(out, q, lengths, lin_lo, lin_span, egocentric):  # pragma: no cover - numba
    row = np.empty(out.shape[1])
    for n in range(q.shape[0]):
        joint_row(row, q[n], lengths, lin_lo, lin_span, egocentric)
        out[n] = row


def n_branch_features(n_tubes: int) -> int:
    """How many branch features n tubes give: the stability measure and one twist per tube."""
    return 1 + n_tubes


def branch_features(stability: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """(N, 1 + n) features of equilibria with stability measures (N,) and base twists u_z(0) (N, n), 1/m."""
    stability = np.atleast_1d(np.asarray(stability, dtype=np.float64))
    twists = np.atleast_2d(np.asarray(twists, dtype=np.float64))
    return np.concatenate([np.arcsinh(stability)[:, None], twists / TWIST_SCALE], axis=1)


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def base_features(base: np.ndarray, lo: np.ndarray, hi: np.ndarray, roll_limit: bool = False) -> np.ndarray:
    """(N, 5) features of base joints (N, 4) = [ψ, φ, θ, r] with limits lo, hi (4,): ψ, φ and r onto
    [-1, 1] over their limits, θ as (cos θ, sin θ) (a roll may be unbounded, and ±π are one pose);
    roll_limit: (N, 6), θ onto [-1, 1] over its limits last (0 where the roll is unbounded)."""
    base = np.atleast_2d(np.asarray(base, dtype=np.float64))
    lin = [0, 1, 3]
    span = np.maximum(hi[lin] - lo[lin], 1e-12)
    x = 2.0 * (base[:, lin] - lo[lin]) / span - 1.0
    th = base[:, 2]
    cols = [x[:, 0], x[:, 1], np.cos(th), np.sin(th), x[:, 2]]
    if roll_limit:
        bounded = np.isfinite(lo[2]) and np.isfinite(hi[2])
        cols.append(2.0 * (th - lo[2]) / max(hi[2] - lo[2], 1e-12) - 1.0 if bounded else np.zeros_like(th))
    return np.stack(cols, axis=1)


class Observer:
    """The observation of a spec on a robot, batched: `flat` (N, d) float32 and `goal_dict` for HER."""

    def __init__(self, spec: ObservationSpec, robot: Robot):
        self.spec = spec
        self.scaling = JointScaling.for_robot(robot, spec)
        self.n_tubes = robot.n_tubes
        self.nb = robot.n_base_joints
        self.base_lo, self.base_hi = base_bounds(robot)
        self.n_base = spec.n_base_features(self.nb)
        self.size = spec.size(robot.n_tubes) + self.n_base

    def _base(self, q: np.ndarray) -> np.ndarray:
        """Base features (N, 5) of q (N, n_joints)."""
        return base_features(q[:, :self.nb], self.base_lo, self.base_hi, self.spec.roll_limit_feature)

    def joints(self, q: np.ndarray) -> np.ndarray:
        """Joint features (N, 3n), float64; with a base (N, 5 + 3n), the base's first."""
        s = self.scaling
        q = _f64(np.atleast_2d(q))
        out = np.empty((q.shape[0], 3 * self.n_tubes))
        _joints_batch(out, _f64(q[:, self.nb:]), s.lengths, s.lin_lo, s.lin_span, self.spec.egocentric)
        return np.concatenate([self._base(q), out], axis=1) if self.nb else out

    def flat(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray, tolerance: float,
             branch: np.ndarray | None = None) -> np.ndarray:
        """Flat observations (N, d), float32, of measured joints q, measured tips and goals; with the
        spec's branch features, `branch` (N, 1 + n) from branch_features() (ValueError without)."""
        s, sp = self.scaling, self.spec
        q = _f64(np.atleast_2d(q))
        k = self.n_base
        nbf = n_branch_features(self.n_tubes) if sp.branch_features else 0
        out = np.empty((q.shape[0], self.size - k - nbf), dtype=np.float32)
        _observe_batch(out, _f64(q[:, self.nb:]), _f64(np.atleast_2d(tip)), _f64(np.atleast_2d(goal)),
                       s.lengths, s.lin_lo, s.lin_span, sp.egocentric, sp.vector, float(sp.error_scale),
                       sp.tolerance_feature(tolerance))
        if nbf:
            if branch is None or np.shape(branch) != (q.shape[0], nbf):
                raise ValueError(f"this observation ends with {nbf} branch features per row (stability, "
                                 f"twists); got {None if branch is None else np.shape(branch)}")
            out = np.concatenate([out, np.asarray(branch, dtype=np.float32)], axis=1)
        return np.concatenate([self._base(q).astype(np.float32), out], axis=1) if k else out

    def goal_dict(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray, tolerance: float) -> dict[str, np.ndarray]:
        """Dict observation for HER: joints + tolerance, tracked tip and goal (in units of error_scale)."""
        if self.spec.branch_features:
            raise ValueError("branch_features are for flat observations (not HER's goal dict)")
        sc = self.spec.error_scale
        j = self.joints(q)
        tol = np.full((j.shape[0], 1), self.spec.tolerance_feature(tolerance))
        return {"observation": np.concatenate([j, tol], axis=1).astype(np.float32),
                "achieved_goal": (np.atleast_2d(tip) / sc).astype(np.float32),
                "desired_goal": (np.atleast_2d(goal) / sc).astype(np.float32)}

    def __call__(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray, tolerance: float,
                 branch: np.ndarray | None = None):
        """The spec's observation: flat array, or the goal dict when goal-conditioned."""
        if self.spec.goal_conditioned:
            return self.goal_dict(q, tip, goal, tolerance)
        return self.flat(q, tip, goal, tolerance, branch)
