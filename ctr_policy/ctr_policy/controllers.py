"""Controllers: trained policies, Jacobian pseudo-inverse, constrained DLS, hybrid.

A controller is a function delta(state, model, limits) -> Δq (N, n_joints: 2n, 4 + 2n on an RCM base)
of a ControlState (measured joints and tip, goal, goal velocity), the kinematic model it may use and
the ControlLimits.
`constrained` says whether the runner projects q + Δq onto the feasible set (every controller but
the Jacobian law of [Thesis] eq. 3.12, which knows no joint limits; keys: ctr_sim.sources).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import yaml

from ctr_description import Robot, load_robot
from ctr_sim.envs.actions import ActionScaling
from ctr_sim.envs.core import ReachConfig
from ctr_sim.envs.observation import ObservationSpec, Observer, branch_features
from ctr_sim.kinematics import KinematicModel

from .control_state import ControlLimits, ControlState
from .jacobian_estimator import EstimatorSettings, JacobianEstimator
from .normalisation import ObsNormalisation
from .stall_counter import StallCounter
from .tip_estimator import BranchTip

POLICY_DIR = Path(__file__).parent / "policies"
# the rig's constant-curvature policy: `ppo.yaml`'s (rig_3tube_ppo, the [Thesis] recipe's heir and the
# start of every rig policy's training) continued by `ppo_precise.yaml` to reach nearly every target in
# 100 steps and stay on it (docs/plant_and_model.md, "A constant-curvature policy for the edge of the workspace")
SHIPPED_POLICY = POLICY_DIR / "rig_3tube_ppo_precise"
# the policy `policy:=shipped` means on each shipped robot description (the rig's by default)
SHIPPED_BY_ROBOT = {"rig_3tube": SHIPPED_POLICY.name, "rcm_3tube": "rcm_3tube_ppo_full",
                    "rcm_1tube": "rcm_1tube_ppo_proximal"}


# on the rig's exact (Cosserat) mechanics `policy:=shipped` means the policy trained on them
SHIPPED_BY_ROBOT_MODEL = {("rig_3tube", "cosserat"): "rig_3tube_ppo_cosserat"}


def shipped_policy(robot: str | None = None, model: str | None = None) -> Path:
    """The shipped policy folder for a robot description's name (the rig's policy for any other) and the
    controller's kinematic model (None: the one the robot's policy was trained on)."""
    name = SHIPPED_BY_ROBOT_MODEL.get((robot or "rig_3tube", model or ""))
    return POLICY_DIR / (name or SHIPPED_BY_ROBOT.get(robot or "", SHIPPED_POLICY.name))


def translation_mask(robot: Robot) -> np.ndarray:
    """Which joints of q (n_joints,) are translations (metres): the base's insertion r and each β."""
    nb, n = robot.n_base_joints, robot.n_tubes
    mask = np.zeros(robot.n_joints, dtype=bool)
    mask[nb : nb + n] = True
    if nb:
        mask[3] = True  # r of [ψ, φ, θ, r]
    return mask


def numerical_jacobian(model, q: np.ndarray, h_trans: float = 1e-6, h_rot: float = 1e-5,
                       twists: np.ndarray | None = None) -> np.ndarray:
    """Position Jacobians (N, 3, n_joints) of the tip by central differences, one batched FK call.

    Steps h_trans on translations and h_rot on rotations, read off the model's robot (with an RCM
    base q = [ψ, φ, θ, r, β, α]); without one on the model, the first half of q are translations.
    twists (N, n): on the Cosserat model every probe of a row starts Newton from the row's twist u_z(0),
    so the Jacobian is the one of the branch the tubes follow (a batch is otherwise solved cold, and
    where the tubes are wound a cold solve can be another equilibrium, centimetres away)."""
    q = np.atleast_2d(q)
    nj = q.shape[1]
    robot = getattr(model, "robot", None)
    if isinstance(robot, Robot) and robot.n_joints == nj:
        h = np.where(translation_mask(robot), h_trans, h_rot)
    else:
        h = np.array([h_trans] * (nj // 2) + [h_rot] * (nj // 2))
    d = np.eye(nj) * h
    qq = np.concatenate([q[:, None, :] + d[None], q[:, None, :] - d[None]], axis=1)
    if twists is None:
        p = model.tip_position(qq.reshape(-1, nj))
    else:
        p = model.solve(qq.reshape(-1, nj), initial_guess=np.repeat(twists, 2 * nj, axis=0), n_points=None).position
    p = p.reshape(q.shape[0], 2 * nj, 3)
    return ((p[:, :nj] - p[:, nj:]) / (2 * h)[None, :, None]).transpose(0, 2, 1)


def damped_pinv_step(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Batched damped least squares Jᵀ(JJᵀ + λ²I)⁻¹e: (N,3,m), (N,3) -> (N,m)."""
    JJt = J @ J.transpose(0, 2, 1) + (damping**2) * np.eye(J.shape[1])[None]
    return (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, e[..., None]))[..., 0]


class Controller:
    """Base class: name, whether its commands are projected onto the joint constraints, and delta()."""

    name = "controller"
    constrained = True
    env_config: dict[str, Any] | None = None  # observation settings a learned controller needs
    obs_tolerance: float | None = None

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        """Joint increments (N, n_joints) for the batched state."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget what earlier calls taught (controllers with memory); a no-op for the memoryless."""

    def recalibrated(self, table: Any = None) -> None:
        """The model's tubes were refitted (ctr_policy.online_calibration): drop what was planned on the
        old ones; a no-op for controllers that plan nothing ahead. table: the new tubes' Cosserat
        workspace (ctr_sim.workspace) where the caller built one (a node, off its control thread)."""


def controller_config(ctrl: Controller, robot: str | Robot | None = None, model: str | None = None,
                      **overrides) -> ReachConfig:
    """The settings a controller runs with: a learned one's training options, robot/model otherwise.

    A policy keeps its training robot; an explicit `model` beats the one it was trained on.
    """
    kw = {k: v for k, v in (("robot", robot), ("model", model)) if v}
    kw.update(ctrl.env_config or {})
    if model:
        kw["model"] = model
    kw.update(overrides)
    return ReachConfig(**kw)


def control_setup(cfg: ReachConfig) -> tuple[Robot, KinematicModel, ControlLimits]:
    """Robot, kinematic model and limits of a controller's settings."""
    from ctr_sim.kinematics import make_model

    robot = cfg.robot if isinstance(cfg.robot, Robot) else load_robot(cfg.robot)
    return robot, make_model(cfg.model, robot), ControlLimits(robot, cfg.step_limits(robot.n_tubes,
                                                                                   robot.n_base_joints))


class JacobianController(Controller):
    """[Thesis] eq. 3.12: q̇ = J⁺[ẋ_d + K(x_d - x)], K = 2I, integrated over dt, no joint limits."""

    name = "jacobian"
    constrained = False

    def __init__(self, gain: float = 2.0, dt: float = 0.1):
        self.gain = gain
        self.dt = dt

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        J = numerical_jacobian(model, state.q)
        v = state.velocity() + self.gain * state.error
        return self.dt * (np.linalg.pinv(J) @ v[..., None])[..., 0]


class DLSController(Controller):
    """Damped least squares in step-limit units, clipped to the per-step limits, constraint-aware.

    Joints are scaled by their per-step limits (so metres and radians weigh alike); the step is
    scaled down to fit the limits; translations the constraints block are removed and the step
    re-solved once, and the runner projects the result onto the feasible set.
    """

    name = "dls"

    def __init__(self, damping: float = 1e-5, gain: float = 1.0, inner_iterations: int = 1,
                 active_joints: str = "all"):
        self.damping = damping
        self.gain = gain
        self.inner_iterations = inner_iterations  # > 1: Gauss-Newton on the model within one step's limits
        self.active_joints = active_joints  # ReachConfig's: 'base' (proximal) and 'tubes' hold the others
        self._masks: dict[str, np.ndarray] = {}

    def jacobian(self, model: KinematicModel, limits: ControlLimits, q: np.ndarray,
                 twists: np.ndarray | None = None) -> np.ndarray:
        """The model's position Jacobians (N, 3, n_joints), held joints' columns zero (they never move);
        twists: each row's branch on the Cosserat model (numerical_jacobian)."""
        J = numerical_jacobian(model, q, twists=twists)
        if self.active_joints == "all":
            return J
        robot = limits.robot
        if robot.digest not in self._masks:
            self._masks[robot.digest] = ReachConfig(active_joints=self.active_joints).active_mask(robot)
        return J * self._masks[robot.digest][None, None, :]

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        """Later inner iterations use the model's tip at the trial q (the measured one only at the start)."""
        from ctr_description.constraints import project

        S = limits.step
        total = self._one(model, limits, state.q, state.error, limit=self.inner_iterations == 1)
        for _ in range(self.inner_iterations - 1):
            q = project(limits.robot, state.q + total)
            e = state.goal - model.tip_position(q)
            total = (q - state.q) + self._one(model, limits, q, e, limit=False)
        return self._fit(total / S) * S

    @staticmethod
    def _fit(a: np.ndarray) -> np.ndarray:
        """Scale a to the step limits; a move of up to 3 steps is split into equal whole steps so that
        the last one lands on the goal instead of a saturated step leaving a small remainder."""
        m = np.max(np.abs(a), axis=1, keepdims=True)
        k = np.where(m <= 3.0, np.ceil(m - 1e-9), m)
        return a / np.maximum(1.0, k)

    def _one(self, model: KinematicModel, limits: ControlLimits, q0: np.ndarray, err: np.ndarray,
             limit: bool = True, jacobian: np.ndarray | None = None) -> np.ndarray:
        """One constrained step from q0 on err; jacobian (N, 3, n_joints): given, else the model's at q0."""
        from ctr_description.constraints import project

        S = limits.step
        J = (self.jacobian(model, limits, q0) if jacobian is None else jacobian) * S[None, None, :]
        e = self.gain * err
        a = self._solve(J, e, limit)
        applied = project(limits.robot, q0 + a * S) - q0
        blocked = np.abs(applied - a * S) > 0.5 * np.abs(a * S) + 1e-12
        blocked[:, ~translation_mask(limits.robot)] = False
        if blocked.any():
            rows = np.flatnonzero(blocked.any(axis=1))
            Jb = J[rows] * (~blocked[rows])[:, None, :]
            a[rows] = self._solve(Jb, e[rows], limit)
        return a * S

    def _solve(self, J: np.ndarray, e: np.ndarray, limit: bool = True) -> np.ndarray:
        a = damped_pinv_step(J, e, self.damping)
        return self._fit(a) if limit else a


class FeedbackDLSController(DLSController):
    """Constrained DLS on the measured tip with a Jacobian corrected online from observed motion.

    The model's Jacobian is corrected by what the measured motion shows (JacobianEstimator:
    Broyden updates of a correction D, forgotten on a new target or a growing error). Inner
    iterations (Gauss-Newton within one step's limits) use the measured tip moved by the model's
    predicted change plus D's: they refine where the plant is like the model, and every outer
    step starts again from the measurement, so the loop converges to the measured tip on a plant
    the model gets wrong. With `chord` they keep the step's Jacobian. On the Cosserat model a moving
    goal's step also climbs the stability measure in the Jacobian's null space near a fold
    (`raise_stability`). It keeps state between calls (one row per environment of the batch).
    """

    name = "dls_feedback"

    def __init__(self, damping: float = 1e-5, gain: float = 1.0, inner_iterations: int = 1,
                 settings: EstimatorSettings | None = None, active_joints: str = "all", chord: bool = True,
                 fresh_after: int = 3, raise_stability: float = 3.0, null_step: float = 0.25):
        super().__init__(damping=damping, gain=gain, inner_iterations=inner_iterations, active_joints=active_joints)
        # Cosserat: for a moving goal, where the branch's stability measure is under raise_stability, the step
        # also moves in the null space of the tip's Jacobian up the measure's gradient (up to null_step of a
        # step limit, more the nearer the fold), so tracking a path drifts away from a fold instead of into it
        # (0: off). A goal that stands still is left to the refinement and the guard: on 500 precision targets
        # the extra motion near goals that lie at a fold cost a snap (null_step 0.5) or a miss (0.25); on the
        # demo circle 0.25 tracked closer than 0.5 (bench/fold_tracking.py: 0.009 vs 0.018 mm mean)
        if not (raise_stability >= 0.0 and 0.0 <= null_step <= 1.0):
            raise ValueError(f"raise_stability must be >= 0 and null_step in [0, 1], got {raise_stability!r}, "
                             f"{null_step!r}")
        self.raise_stability = float(raise_stability)
        self.null_step = float(null_step)
        self._goal: np.ndarray | None = None  # each row's goal at the last call (which goals move)
        self.estimator = JacobianEstimator(settings)
        # a row whose measured error has not improved for this many calls solves a Jacobian at every inner
        # iterate (Newton, not the chord): where J is ill-conditioned the chord's iterates can cycle
        self.fresh_after = fresh_after
        self.stall = StallCounter()  # any move of the goal is a new one
        # inner iterations reuse the step's (corrected) Jacobian, a chord method: on the Cosserat model a
        # Jacobian is 12 solves (central differences), and four of them were three quarters of the call;
        # with the branch-following model no worse on 500 targets (docs/plant_and_model.md)
        self.chord = chord
        from .tip_estimator import BranchTip

        self.branch = BranchTip()  # the model's branch per row, followed from call to call (`track`)

    def track(self, model: KinematicModel, q: np.ndarray) -> np.ndarray:
        """The model's tips (N, 3) at q on each row's branch, remembered for the next call: a caller that
        moves the rows without this controller (a hybrid's plan) calls it every step to keep the branch."""
        return self.branch(model, q)

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        from ctr_description.constraints import project

        S = limits.step
        moving = np.linalg.norm(state.velocity(), axis=1) > 0.0
        if self._goal is not None and self._goal.shape == state.goal.shape:
            moving |= np.any(state.goal != self._goal, axis=1)
        self._goal = state.goal.copy()
        # the model on the branch each row follows (Cosserat: its tips, Jacobians and trial tips solved from
        # the row's twist, not cold)
        tip0 = self.track(model, state.q)
        uz = self.branch.twists

        def tip_at(q: np.ndarray) -> np.ndarray:
            return model.tip_position(q) if uz is None else model.solve(q, initial_guess=uz, n_points=None).position

        J = self.estimator(state.q, state.tip, state.goal, lambda q: self.jacobian(model, limits, q, uz), S)
        D = J - self.estimator.model_jacobian

        def predicted(total: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            q = project(limits.robot, state.q + total)
            moved = q - state.q
            return q, state.tip + tip_at(q) - tip0 + np.einsum("ikj,ij->ik", D, moved)

        total = self._one(model, limits, state.q, state.error, limit=self.inner_iterations == 1, jacobian=J)
        if self.inner_iterations == 1:
            return self._away_from_folds(model, limits, state.q, uz, J, self._fit(total / S) * S, moving)
        fresh = self._stalled(state) if self.chord else np.ones(len(total), dtype=bool)
        # each row takes the iterate whose step (as sent: fitted to the limits) its model predicts nearest
        # the goal, not the last: where J is ill-conditioned the iterates can overshoot, or aim at a solution
        # many steps away whose first step gains nothing (a refinement that took the last one cycled
        # 0.7-0.8 mm from a goal that plain Gauss-Newton reaches in eight steps)
        best, best_err = total.copy(), np.full(len(total), np.inf)
        for k in range(self.inner_iterations):
            sent = self._fit(total / S) * S
            q, pred = predicted(sent)
            err = np.linalg.norm(state.goal - pred, axis=1)
            better = err < best_err
            best[better], best_err[better] = total[better], err[better]
            if k == self.inner_iterations - 1:
                break
            if not np.array_equal(sent, total):  # a move of more than one step: iterate from its end
                q, pred = predicted(total)
            Jq = J.copy()
            if fresh.any():
                Jq[fresh] = self.jacobian(model, limits, q[fresh], None if uz is None else uz[fresh]) + D[fresh]
            total = (q - state.q) + self._one(model, limits, q, state.goal - pred, limit=False, jacobian=Jq)
        return self._away_from_folds(model, limits, state.q, uz, J, self._fit(best / S) * S, moving)

    def _away_from_folds(self, model: KinematicModel, limits: ControlLimits, q: np.ndarray, uz: np.ndarray | None,
                         J: np.ndarray, step: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """step (N, n_joints) plus, for rows with a moving goal (N,) whose branch's stability measure is under
        raise_stability, a move in the null space of J (N, 3, n_joints) up the measure's gradient: to first
        order the tip does not move. Its size grows from 0 at raise_stability to null_step (of the step
        limits) at the fold, within what the task step leaves of the limits. The gradient: forward
        differences on the branch."""
        stability = self.branch.stability
        if not self.raise_stability or uz is None or stability is None:
            return step
        rows = np.flatnonzero(moving & (stability < self.raise_stability))
        if rows.size == 0:
            return step
        S = limits.step
        m, nj = rows.size, q.shape[1]
        h = 1e-2  # of a step limit: 10 µm, 0.05°
        probe = np.repeat(q[rows], nj, axis=0).reshape(m, nj, nj)
        probe[:, np.arange(nj), np.arange(nj)] += h * S
        sol = model.solve(probe.reshape(m * nj, nj), initial_guess=np.repeat(uz[rows], nj, axis=0), n_points=None)
        g = (sol.stability.reshape(m, nj) - stability[rows, None]) / h  # per step limit of each joint
        if self.active_joints != "all":  # held joints stay held
            g = g * ReachConfig(active_joints=self.active_joints).active_mask(limits.robot)[None, :]
        fine = (sol.converged & sol.followed).reshape(m, nj).all(axis=1)
        Js = J[rows] * S[None, None, :]
        z = g - np.einsum("ijk,ik->ij", np.linalg.pinv(Js) @ Js, g)  # (I - J+ J) g
        size = np.max(np.abs(z), axis=1)
        task = np.max(np.abs(step[rows] / S), axis=1)
        want = self.null_step * np.clip(1.0 - stability[rows] / self.raise_stability, 0.0, 1.0)
        amount = np.minimum(want, np.maximum(1.0 - task, 0.0))
        ok = fine & (size > 1e-12)
        out = step.copy()
        out[rows[ok]] += (amount[ok] / size[ok])[:, None] * z[ok] * S
        return out

    def _stalled(self, state: ControlState) -> np.ndarray:
        """Rows whose measured error has not improved for `fresh_after` calls on a goal that stood still (a
        moving goal, tracked a step behind, is no stall)."""
        self.stall.update(state.goal, np.linalg.norm(state.error, axis=1))
        return self.stall.since >= self.fresh_after

    def reset(self) -> None:
        self.estimator.reset()
        self.branch.reset()
        self.stall.reset()
        self._goal = None


class NumpyActor:
    """The deterministic actor of an SB3 on-policy MLP (PPO/A2C) as plain numpy matrix products.

    Torch's per-call overhead dominates single-state inference (~0.3-1 ms); the same network in
    numpy takes a few tens of microseconds, which a 100 Hz control loop needs. Built only for the
    architectures it can reproduce exactly (Linear + Tanh/ReLU layers, Box actions); `from_model`
    returns None otherwise and the caller keeps using model.predict.
    """

    _ACTS: ClassVar[dict[str, Callable[[np.ndarray], np.ndarray]]] = {
        "Tanh": np.tanh, "ReLU": lambda x: np.maximum(x, 0.0), "Identity": lambda x: x}

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray, str]], low: np.ndarray, high: np.ndarray):
        self.layers = layers
        self.low, self.high = low, high

    @classmethod
    def from_model(cls, model) -> NumpyActor | None:
        import torch
        from gymnasium import spaces

        pol = getattr(model, "policy", None)
        if not (isinstance(model.action_space, spaces.Box) and hasattr(pol, "mlp_extractor")
                and hasattr(pol, "action_net") and isinstance(model.observation_space, spaces.Box)):
            return None
        if getattr(pol, "share_features_extractor", True) is False and not isinstance(
                getattr(pol, "pi_features_extractor", None), torch.nn.Flatten):
            return None
        layers: list[tuple[np.ndarray, np.ndarray, str]] = []
        pending = None
        for m in [*pol.mlp_extractor.policy_net, pol.action_net]:
            if isinstance(m, torch.nn.Linear):
                if pending is not None:
                    layers.append((*pending, "Identity"))
                pending = (m.weight.detach().cpu().numpy().astype(np.float64).T,
                           m.bias.detach().cpu().numpy().astype(np.float64))
            elif type(m).__name__ in cls._ACTS and pending is not None:
                layers.append((*pending, type(m).__name__))
                pending = None
            else:
                return None
        if pending is not None:
            layers.append((*pending, "Identity"))
        return cls(layers, model.action_space.low.astype(np.float64), model.action_space.high.astype(np.float64))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        h = np.asarray(obs, dtype=np.float64)
        for W, b, act in self.layers:
            h = self._ACTS[act](h @ W + b)
        return np.clip(h, self.low, self.high)


class PolicyController(Controller):
    """A trained SB3 policy with its observation spec and normalisation, acting deterministically."""

    name = "policy"

    def __init__(self, model, env_config: dict[str, Any], norm: ObsNormalisation | None, obs_tolerance: float | None):
        from gymnasium import spaces

        self.model = model
        self.env_config = env_config
        self.norm = norm
        self.obs_tolerance = obs_tolerance
        self.spec = ObservationSpec.from_config(env_config, isinstance(model.observation_space, spaces.Dict))
        self.scaling = ActionScaling.from_config(env_config)
        self.active_joints = str(env_config.get("active_joints", "all"))  # which joints its actions move
        self.actor = NumpyActor.from_model(model)
        self._observers: dict[str, Observer] = {}
        self._branch = BranchTip()  # branch features: the equilibrium on the model, followed per row

    @property
    def tolerance(self) -> float:
        """The tolerance δ its observation carries (where its training ended)."""
        return self.obs_tolerance if self.obs_tolerance is not None else 1e-3

    @staticmethod
    def _final_tolerance(env_cfg: dict[str, Any]) -> float | None:
        from ctr_sim.envs.tolerance import ToleranceSchedule

        return ToleranceSchedule.from_any(env_cfg.get("tolerance")).end

    @classmethod
    def from_dir(cls, path: str | Path | None = None, device: str = "cpu") -> PolicyController:
        """Load a training output folder (model.zip, normalization.json, config.yaml); default: shipped.

        Raises PolicyLoadError (one line, what is wrong) for anything that is not such a folder.
        """
        from .algorithms import ALGOS, algorithm

        p = Path(path) if path is not None else SHIPPED_POLICY
        if p.suffix == ".zip":
            p = p.parent
        if not p.is_dir():
            raise PolicyLoadError(f"{p}: not a training output folder (model.zip, config.yaml, normalization.json)")
        cfg = _read_config(p / "config.yaml")
        algo_name = cfg.get("algo")
        if not isinstance(algo_name, str) or algo_name.lower() not in ALGOS:
            raise PolicyLoadError(f"{p / 'config.yaml'}: algo must be one of {sorted(ALGOS)}, "
                                  f"got {_clip(repr(algo_name), 80)}")
        env_cfg = cfg.get("env", {})
        if not isinstance(env_cfg, dict):
            raise PolicyLoadError(f"{p / 'config.yaml'}: env must be a mapping, got {type(env_cfg).__name__}")
        env_cfg = dict(env_cfg)
        try:
            env = None
            if cfg.get("her"):  # SB3 rebuilds a HER replay buffer on load and needs a goal env for it
                from ctr_sim.envs.vec import CtrReachVecEnv

                env = CtrReachVecEnv(1, goal_env=True, **env_cfg)
            model = algorithm(algo_name).load(str(p / "model.zip"), env=env, device=device)
            norm_file = p / "normalization.json"
            norm = ObsNormalisation.from_json(json.loads(norm_file.read_text())) if norm_file.exists() else None
            return cls(model, env_cfg, norm, cls._final_tolerance(env_cfg))
        except PolicyLoadError:
            raise
        except Exception as exc:  # SB3/torch/zip raise many types for a damaged file; one error for the caller
            raise PolicyLoadError(f"{p}: {type(exc).__name__}: {_clip(str(exc))}") from None

    @classmethod
    def from_model(cls, model, venv, cfg: dict[str, Any]) -> PolicyController:
        """Wrap a model being trained, with the live normalisation statistics of its VecNormalize."""
        norm = None
        if hasattr(venv, "obs_rms") and getattr(venv, "norm_obs", False):
            norm = ObsNormalisation.from_vecnormalize(venv)
        env_cfg = dict(cfg.get("env", {}))
        base = venv.venv if hasattr(venv, "venv") else venv
        # The tolerance feature must lie where training has been (its normalisation is learnt from it).
        return cls(model, env_cfg, norm, base.core.current_tolerance())

    def normalise(self, obs):
        """Apply the training-time observation normalisation (flat or per Dict key)."""
        return self.norm(obs) if self.norm is not None else obs

    def observer(self, robot: Robot) -> Observer:
        """The observation of this policy's spec on `robot` (its training robot)."""
        if robot.digest not in self._observers:
            self._observers[robot.digest] = Observer(self.spec, robot)
        return self._observers[robot.digest]

    def reset(self) -> None:
        """A new plant: the branch features start from a cold solve."""
        self._branch.reset()

    def branch(self, model: KinematicModel, q: np.ndarray) -> np.ndarray | None:
        """The branch features of joints q (N, n_joints) on `model` where the spec has them (the model
        must be the Cosserat one; its branch is followed from call to call), else None."""
        if not self.spec.branch_features:
            return None
        self._branch(model, q)
        if self._branch.twists is None:
            raise ValueError(f"policy observes the branch of a Cosserat equilibrium (branch_features); "
                             f"its model here is {type(model).__name__}")
        return branch_features(self._branch.stability, self._branch.twists)

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        obs = self.normalise(self.observer(limits.robot)(state.q, state.tip, state.goal, self.tolerance,
                                                         self.branch(model, state.q)))
        if self.actor is not None:
            a = self.actor(obs)
        else:
            a, _ = self.model.predict(obs, deterministic=True)
        norm = np.linalg.norm(state.error, axis=-1)
        active = ReachConfig(active_joints=self.active_joints).active_mask(limits.robot)
        if active.all():
            return self.scaling.to_delta(a, limits.step, norm)
        # a proximal (or distal-on-base) policy acts on the active joints only; the held ones get 0
        delta = np.zeros((np.atleast_2d(a).shape[0], limits.robot.n_joints))
        delta[:, active] = self.scaling.to_delta(a, limits.step[active], norm)
        return delta


class PolicyLoadError(ValueError):
    """A policy folder cannot be loaded; the message (one line) says which file and why."""


def _clip(text: str, limit: int = 200) -> str:
    """One line of at most `limit` characters (messages never quote unbounded input)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _read_config(path: Path) -> dict[str, Any]:
    """A training config.yaml as a mapping (safe YAML, no aliases); PolicyLoadError otherwise."""
    from ctr_description.loader import parse_yaml

    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise PolicyLoadError(f"{path}: cannot be read: {type(exc).__name__}") from None
    try:
        cfg = parse_yaml(text)
    except yaml.YAMLError as exc:
        raise PolicyLoadError(f"{path}: not valid YAML: {_clip(str(exc))}") from None
    if not isinstance(cfg, dict):
        raise PolicyLoadError(f"{path}: must be a mapping (algo, env, ...), got {type(cfg).__name__}")
    return cfg


class HybridController(Controller):
    """The policy until the measured tip is within `switch` of the goal, or after `stall_steps` on a
    goal, or once the policy has not improved the measured error for `patience` steps (it circles a
    fold or a local minimum: on the Cosserat plant), then a refinement on the measured tip:
    constrained DLS with an online-corrected Jacobian by default.

    A goal still farther than `switch` when the policy stalls, or presses a joint against its limit
    for `press_steps` calls, is planned in joint space first
    (`replan`, ctr_policy.ik_planner: multi-start IK on the model, the solution fewest steps away):
    the robot moves there in a straight joint-space line, which gets round what stalled the policy
    (a bounded joint at its limit with the goal the long way round), and the refinement finishes.
    On the Cosserat model every goal farther than `switch` is planned at once, snap-free
    (ctr_policy.stable_planner: a straight path, or legs by way of the aligned tubes, checked on the
    model's branch with `margin`): the policy's own moves cross folds (the tubes snap), and behind the
    stability guard it stalls. Such a plan is taken only if it ends at most half as far from the goal
    as the tip is; it hands over to the refinement at `handover` (the refinement's last steps land
    nearer the goal than a plan's), goes on along the plan if the refinement stalls short of its end,
    and a refinement stuck farther than `handover` plans afresh. With `background` (the policy node's
    default) a Cosserat plan is made on a worker thread while the refinement goes on, and is taken up
    from where the robot has got to when it is done."""

    name = "hybrid"

    def __init__(self, policy: PolicyController, switch: float = 2e-3, dls: DLSController | None = None,
                 stall_steps: int = 100, patience: int = 20, goal_jump: float = 2e-3, replan: bool = True,
                 press_steps: int = 3, margin: float = 0.1, candidates: int = 32, ensemble: int = 1,
                 handover: float = 5e-3, background: bool = False):
        self.policy = policy
        # Cosserat plans on a worker thread (a node: a plan is 0.3-0.5 s, 30-50 ticks): the rows refined
        # meanwhile, the plan adopted at the first call after it is done; off, each call plans at once
        # (an evaluation's steps wait for their plans, as before)
        self.background = background
        # (future, rows, their goals as counted, their q when planned)
        self._job: tuple[Any, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._worker = None
        # a Cosserat plan hands over to the refinement this far from the goal: its last step would otherwise
        # cross the 1 mm a targeting episode stops at anywhere (0.80 vs 0.41 mm mean final error)
        self.handover = handover
        self.ensemble = ensemble  # plants a Cosserat plan must keep off their folds (as StabilityGuard's)
        self.margin = margin  # least stability measure of a planned path on the Cosserat model
        self.candidates = candidates  # workspace samples the stable planner checks per goal
        self.switch = switch
        self.stall_steps = stall_steps
        self.patience = patience
        self.goal_jump = goal_jump
        self.replan = replan
        # the refinement moves the joints the policy moves (a proximal policy's tubes stay held)
        self.dls = dls or FeedbackDLSController(inner_iterations=4, active_joints=policy.active_joints)
        self.env_config = policy.env_config
        self.obs_tolerance = policy.obs_tolerance
        self.stall = StallCounter(goal_jump, tolerance=1e-5)
        self._latched = np.zeros(0, dtype=bool)
        self._plan: np.ndarray | None = None  # (N, n_joints) joint goals of planned rows
        self._planned = np.zeros(0, dtype=bool)  # rows moving to their plan
        self._resumed = np.zeros(0, dtype=bool)  # planned rows back on their plan after a stalled handover
        self._handed = np.zeros(0, dtype=np.int64)  # calls a planned row has been refined short of its plan's end
        self._leg = np.zeros(0, dtype=bool)  # planned rows on a leg before their plan's last (to a waypoint)
        self._queue: np.ndarray | None = None  # (N, WAYPOINTS, n_joints) a Cosserat plan's waypoints, goal last
        self._wp = np.zeros(0, dtype=np.int64)  # the waypoint each planned row moves to
        self._tried = np.zeros(0, dtype=bool)  # rows planned once on this goal (no second plan)
        self._held = np.zeros(0, dtype=np.int64)  # consecutive calls a moving row's joints did not move
        self._q_last: np.ndarray | None = None
        self.press_steps = press_steps
        self._press = np.zeros(0, dtype=np.int64)  # consecutive calls a row's policy step was cut by a limit
        self._table = None  # the Cosserat workspace the stable planner draws its candidates from
        self._ensemble = None  # the plants its plans are checked on (ctr_sim.stability_guard.ensemble_params)

    def _stalled(self, state: ControlState, err: np.ndarray) -> np.ndarray:
        """Rows whose best measured error is `patience` calls old (counted afresh on a new goal)."""
        if not self.stall.tracks(state.goal):
            self._latched = np.zeros(len(err), dtype=bool)
            self._planned, self._tried = np.zeros(len(err), dtype=bool), np.zeros(len(err), dtype=bool)
            self._resumed, self._handed = np.zeros(len(err), dtype=bool), np.zeros(len(err), dtype=np.int64)
            self._leg, self._wp = np.zeros(len(err), dtype=bool), np.zeros(len(err), dtype=np.int64)
            self._queue = None
            self._plan = np.zeros_like(state.q)
        new = self.stall.update(state.goal, err)
        self._planned[new] = self._tried[new] = self._resumed[new] = self._leg[new] = False
        # once stalled, the refinement keeps the goal (handing back would undo its progress)
        self._latched = (self._latched & ~new) | (self.stall.since >= self.patience)
        return self._latched

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        """The refinement runs (on the whole batch) only while some row is near: its Jacobians cost; a
        stateful one then learns from the move since its last call, whoever made it."""
        err = np.linalg.norm(state.error, axis=1)
        stalled = self._stalled(state, err)
        cosserat = getattr(model, "name", "") == "cosserat"
        # on the Cosserat model plans do not wait for the policy to press a limit: it acts only on the rows
        # neither refined nor planned (a 100 Hz tick spends nothing on actions it would throw away)
        out = None if cosserat else self.policy.delta(state, model, limits)
        if self.replan:
            want = stalled if cosserat else stalled | self._pressing(state, out, limits)
            self._update_plans(state, model, limits, want & (err >= self.switch))
        handover = self.handover if cosserat else self.switch
        # a refinement handed over short of its plan's end that stalls there, or is not within half the
        # switch after half its patience (the guard holds it before a fold the plan's straight line keeps
        # off), goes on along the plan and is refined from its end
        refining = self._planned & (err < handover) & ~self._resumed & ~self._leg
        self._handed = np.where(refining, self._handed + 1, 0)
        self._resumed |= refining & (stalled | ((self._handed > self.patience // 2) & (err >= 0.5 * self.switch)))
        moving = (self._planned & ((err >= handover) | self._resumed | self._leg) if self.replan
                  else np.zeros(len(err), dtype=bool))
        # a plan the robot does not follow (a guard on the tubes' real branch holds every step of it) is
        # given up after `patience` calls: the refinement takes over, and plans afresh once it is stuck
        still = np.zeros(len(err), dtype=bool)
        if self._q_last is not None and self._q_last.shape == state.q.shape:
            still = np.max(np.abs(state.q - self._q_last) / limits.step, axis=1) < 0.05
        self._q_last = state.q.copy()
        self._held = np.where(moving & still, (self._held if len(self._held) == len(err) else 0) + 1, 0)
        dropped = self._held >= self.patience
        if dropped.any():
            self._planned[dropped] = self._leg[dropped] = self._resumed[dropped] = False
            moving &= ~dropped
            self._held[dropped] = 0
        # a row that has followed a plan is refined from there on (the policy would press on again)
        near = (err < self.switch) | (state.step_counts() >= self.stall_steps) | stalled | (
            (self._tried & ~self._planned) | (self._planned & ~moving) if self.replan else False)
        if out is None:
            out = np.zeros_like(state.q)
            rest = ~near & ~moving
            if rest.any():
                out[rest] = self.policy.delta(state.rows(rest), model, limits)
        if near.any():
            out[near] = self.dls.delta(state, model, limits)[near]
        elif cosserat and hasattr(self.dls, "track"):
            self.dls.track(model, state.q)  # the refinement's model stays on the branch the plans take the tubes
        if moving.any():
            from .ik_planner import toward

            out[moving] = toward(state.q[moving], self._plan[moving], limits.step)
        return out

    def _pressing(self, state: ControlState, out: np.ndarray, limits: ControlLimits) -> np.ndarray:
        """Rows whose policy step has been cut by the joint constraints (a joint pressed against its limit)
        on `press_steps` consecutive calls: no tip error tells it the goal lies the other way round."""
        from ctr_description.constraints import project

        cut = np.max(np.abs(project(limits.robot, state.q + out) - state.q - out) / limits.step, axis=1) > 0.5
        if self._press.shape != cut.shape:
            self._press = np.zeros(len(cut), dtype=np.int64)
        self._press = np.where(cut, self._press + 1, 0)
        return self._press >= self.press_steps

    def _update_plans(self, state: ControlState, model: KinematicModel, limits: ControlLimits,
                      want: np.ndarray) -> None:
        """Plan joint goals for rows that stalled far from their goal (once per goal); a plan ends when
        the robot is there (the refinement takes over)."""
        from .ik_planner import plan_joint_goals

        # there (to a twentieth of a step: measured joints carry noise): the refinement takes over, also
        # where the plant is not the model and the plan's tip is off the goal
        arrived = self._planned & (np.max(np.abs(state.q - self._plan) / limits.step, axis=1) < 0.05)
        # at a waypoint of a plan the next leg starts
        leg = arrived & self._leg
        self._next_leg(np.flatnonzero(leg), state.q, limits.step)
        arrived &= ~leg
        self._planned &= ~arrived
        self._resumed &= ~arrived
        active = ReachConfig(active_joints=self.policy.active_joints).active_mask(limits.robot)
        if getattr(model, "name", "") == "cosserat":
            if limits.robot.has_base or not active.all():
                return  # the table holds the tubes' own configurations, every joint free
            if self._job is not None:
                if not self._job[0].done():
                    return  # rows wait for the plan in flight (refined meanwhile)
                self._adopt_job(state, limits)
            err = np.linalg.norm(state.error, axis=1)
            # a new goal, or a refinement stuck (the guard holds it at a fold of its branch, e.g. on a moving
            # goal) that has fallen behind: plan afresh, the stall counted anew
            stuck = self._tried & ~self._planned & self._latched & (err >= self.handover)
            rows = np.flatnonzero(((err >= self.switch) & ~self._tried) | stuck)
            if rows.size == 0:
                return
            self._latched[rows] = False
            self.stall.restart(rows, err)
            self.prepare(model, limits.robot)
            # from the branch the tubes are on (the refinement's model follows it), not a cold solve
            uz = getattr(getattr(self.dls, "branch", None), "twists", None)
            tw = uz[rows] if uz is not None and len(uz) == len(state.q) else None
            args = (limits.robot, state.q[rows].copy(), state.goal[rows].copy(), limits.step, err[rows].copy(),
                    None if tw is None else tw.copy(), self._table, self._ensemble)
            if self.background:
                if self._worker is None:
                    from concurrent.futures import ThreadPoolExecutor

                    self._worker = ThreadPoolExecutor(1, thread_name_prefix="hybrid-plan", initializer=_yielding)
                # its own copy of the model (a single-row cold solve warm-starts from the model's last one),
                # solving on one thread: the other cores are the control loop's and the plant's
                background = copy.copy(model)
                background.threads = 1
                job = self._worker.submit(self._stable_plans, background, *args)
                self._job = (job, rows, self.stall.goal[rows].copy(), args[1])
                self._tried[rows] = True  # refined until the plan is adopted; not planned again meanwhile
                return
            waypoints, ok = self._stable_plans(model, *args)
            self._adopt_waypoints(rows, waypoints, ok, state.q, limits.step)
            return
        else:
            rows = np.flatnonzero(want & ~self._tried)
            if rows.size == 0:
                return
            qg, e, _ = plan_joint_goals(model, limits.robot, state.q[rows], state.goal[rows], limits.step,
                                        active, rng=np.random.default_rng(len(rows)))
            ok = e < 0.5 * self.switch  # a plan that lands near the goal on the model
            self._leg[rows] = False
        self._plan[rows[ok]] = qg[ok]
        self._planned[rows[ok]] = True
        self._resumed[rows] = False
        self._tried[rows] = True

    def prepare(self, model: KinematicModel, robot: Robot) -> None:
        """Load what Cosserat plans are drawn from and checked on (the workspace table of the model's tubes,
        the ensemble) now, not in the first plan's tick (0.1-0.15 s from the disk cache)."""
        from ctr_sim.workspace import Workspace

        if self._table is None:
            # the model's tubes (recalibrated ones: a table of their own, not cached; 200k solves, seconds)
            self._table = Workspace.for_robot(model.robot, "cosserat", cache=model.robot is robot)
        if self._ensemble is None:
            from ctr_sim.stability_guard import ensemble_params

            self._ensemble = ensemble_params(model.robot, self.ensemble)

    def _stable_plans(self, model: KinematicModel, robot: Robot, q: np.ndarray, goal: np.ndarray, step: np.ndarray,
                      err: np.ndarray, tw: np.ndarray | None, table: Any,
                      ensemble: dict[str, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
        """Snap-free plans (ctr_policy.stable_planner) of rows at q (M, n_joints) for their goals (M, 3), measured
        errors err (M,) and branches tw (M, n) or None, from the workspace `table`, off the folds of the
        `ensemble`: the waypoints (M, WAYPOINTS, n_joints) and which rows have a plan worth taking. Reads
        nothing of the controller's state but its settings (a worker thread's job)."""
        from .stable_planner import plan_stable_goals

        plan = plan_stable_goals(model, robot, q, goal, step, table, margin=self.margin,
                                 candidates=self.candidates, ensemble=ensemble, twists=tw)
        # a plan is worth its detour only if it ends much nearer the goal than the tip is now; where none
        # does, or the best ends farther than `handover`, more candidates (a goal where the table is
        # sparse: 32 ended 42.9 mm off, 128 4.6 mm; from wound tubes the route by way of the aligned
        # ones 1.2 mm off against 23.7 mm straight) and the nearer plan
        ok = plan.ok & (plan.error < 0.5 * err)
        for more in (4, 16):
            redo = np.flatnonzero(~ok | (plan.error > self.handover))
            if redo.size == 0:
                break
            p2 = plan_stable_goals(model, robot, q[redo], goal[redo], step, table, margin=self.margin,
                                   candidates=more * self.candidates, ensemble=ensemble,
                                   twists=None if tw is None else tw[redo])
            take = p2.ok & (p2.error < 0.5 * err[redo]) & (~ok[redo] | (p2.error < plan.error[redo]))
            for name in ("q_goal", "via", "error", "ok", "waypoints"):
                getattr(plan, name)[redo[take]] = getattr(p2, name)[take]
            ok[redo[take]] = True
        return plan.waypoints, ok

    def _adopt_waypoints(self, rows: np.ndarray, waypoints: np.ndarray, ok: np.ndarray, q: np.ndarray,
                         step: np.ndarray) -> None:
        """Rows with a plan (ok) move along its waypoints from where they are; the others are refined."""
        if self._queue is None:
            self._queue = np.repeat(q[:, None], waypoints.shape[1], axis=1)
        self._queue[rows[ok]] = waypoints[ok]
        self._wp[rows[ok]] = -1
        self._leg[rows] = ok
        self._next_leg(rows[ok], q, step)
        self._planned[rows[ok]] = True
        self._resumed[rows] = False
        self._tried[rows] = True

    def _adopt_job(self, state: ControlState, limits: ControlLimits) -> None:
        """The finished background plan, for the rows still on the goal it was made for (a row whose goal
        jumped since is planned afresh); the robot has moved meanwhile: each row starts at the first of
        its waypoints it is not at, and the guard checks every step of the way."""
        future, rows, goals, q_then = self._job
        self._job = None
        waypoints, ok = future.result()  # a planner error surfaces here, as it would in the call itself
        if self.stall.goal is None or len(self.stall.goal) != len(state.q) or rows.max() >= len(state.q):
            return  # another batch since
        same = np.all(self.stall.goal[rows] == goals, axis=1) & self._tried[rows]
        # a plan's leading copies of where the row was are where it is now: it does not go back first
        waypoints = waypoints.copy()
        back = np.all(waypoints == q_then[:, None], axis=2)
        waypoints[back] = np.broadcast_to(state.q[rows][:, None], waypoints.shape)[back]
        self._adopt_waypoints(rows[same], waypoints[same], ok[same], state.q, limits.step)

    def _next_leg(self, rows: np.ndarray, q: np.ndarray, step: np.ndarray) -> None:
        """Rows at a waypoint of their plan (or starting it) move to the next one not where they are."""
        for r in rows:
            last = self._queue.shape[1] - 1
            k = self._wp[r] + 1
            while k < last and np.max(np.abs(q[r] - self._queue[r, k]) / step) < 0.05:
                k += 1
            self._wp[r] = k
            self._plan[r] = self._queue[r, k]
            self._leg[r] = k < last

    def reset(self) -> None:
        self.dls.reset()
        self.stall.reset()
        self._job = None  # a plan in flight is for rows that are gone
        self._plan = None
        self._q_last = None
        self._press = np.zeros(0, dtype=np.int64)

    def recalibrated(self, table: Any = None) -> None:
        """Plans were made on the old tubes (and may end centimetres off, or cross the plant's folds):
        every row still far from its goal plans again on the new ones, from a workspace table of them
        (`table`, or one built when next needed)."""
        self._planned[:] = self._tried[:] = self._resumed[:] = self._leg[:] = False
        self._table, self._ensemble = table, None
        self._job = None  # planned on the old tubes


def _yielding() -> None:
    """Lower the calling thread's CPU priority (Linux: nice +10 per thread), so that a background plan
    takes the cycles the control loop and the plant leave; where that is not allowed it runs as it is."""
    import os
    import threading

    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
    except (AttributeError, OSError):
        pass


class GuardedController(Controller):
    """Another controller's steps through the stability guard (ctr_sim.stability_guard), batched: what
    policy_node sends on the rig. A step that would snap the tubes or end within `margin` of a snap is
    shortened (halved, or held; a held one is offered along the fold instead, `slide`); each row keeps
    its own equilibrium branch."""

    def __init__(self, inner: Controller, margin: float = 0.1, ensemble: int = 1, slide: bool = True):
        self.inner = inner
        self.margin = margin
        self.slide = slide  # a move held in full is offered along the fold instead (StabilityGuard.slide)
        self.ensemble = ensemble  # plants the guard checks on (ctr_sim.stability_guard)
        self.name = f"{inner.name}+guard"
        self.env_config = inner.env_config
        self.obs_tolerance = inner.obs_tolerance
        self.constrained = inner.constrained
        self._guard = None

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        from ctr_description.constraints import project
        from ctr_sim.stability_guard import StabilityGuard

        dq = self.inner.delta(state, model, limits)
        if self.constrained:
            # the runner projects q + Δq onto the constraints (policy_node projects before its guard too):
            # check the configuration that will be sent, or the guard follows a branch the tubes are not on
            dq = project(limits.robot, state.q + dq) - state.q
        if self._guard is None:
            self._guard = StabilityGuard(model.robot, self.margin, ensemble=self.ensemble)
        elif self._guard.robot is not model.robot:  # recalibrated tubes: each row stays on its branch
            self._guard = self._guard.rebased(model.robot, state.q)
        frac, _, _ = self._guard.fractions(state.q, state.q + dq)
        out = dq * frac[:, None]
        held = (frac == 0.0) & np.any(dq != 0.0, axis=1)
        if self.slide and held.any():
            # a held row asks for its move again next time: offer it the move's part along the fold instead
            here = state.q + out
            from .ik_planner import toward

            cmd = np.where(held[:, None], self._guard.slide(state.q, state.q + dq, held), here)
            cmd = state.q + toward(state.q, cmd, limits.step)  # within one step (a convex set: still feasible)
            frac2, _, _ = self._guard.fractions(here, cmd)
            out[held] = (frac2[:, None] * (cmd - here))[held]
        return out

    def reset(self) -> None:
        self.inner.reset()
        self._guard = None

    def recalibrated(self, table: Any = None) -> None:
        self.inner.recalibrated(table)  # the guard rebases itself on the new model's tubes


class ModelOffsetController(Controller):
    """Another controller acting on policy_node's default tip input (`tip_input: model_offset`,
    ctr_policy.tip_estimator), batched: the model's tip at the measured joints plus a low-pass-filtered
    offset to the measured tip, so that a noisy tracker's noise is averaged over `time_constant` seconds
    instead of chased. One call is one control period (`period`, s: policy_node's 100 Hz)."""

    def __init__(self, inner: Controller, time_constant: float = 0.2, period: float = 0.01):
        from .tip_estimator import BranchTip, OffsetFilter

        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be > 0, got {period!r}")
        self.inner = inner
        self.filter = OffsetFilter(time_constant)
        self.branch = BranchTip()  # the model's tip on the branch the tubes follow, not a cold solve
        self.period = float(period)
        self.name = inner.name
        self.env_config = inner.env_config
        self.obs_tolerance = inner.obs_tolerance
        self.constrained = inner.constrained
        self._t = 0.0

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        predicted = self.branch(model, state.q)
        self._t += self.period
        offset = self.filter.update(self._t, state.tip - predicted)
        return self.inner.delta(replace(state, tip=predicted + offset), model, limits)

    def reset(self) -> None:
        self.inner.reset()
        self.filter.reset()
        self.branch.reset()
        self._t = 0.0

    def recalibrated(self, table: Any = None) -> None:
        self.inner.recalibrated(table)
        self.filter.reset()  # the model's tip moved: the old offset would be filtered in as a jump
        self.branch.reset()


def make_controller(name: str, policy: str | Path | None = None) -> Controller:
    """Controller by name: policy, jacobian, dls, dls_feedback or hybrid (policy path default: the shipped one)."""
    if name == "policy":
        return PolicyController.from_dir(policy)
    if name == "jacobian":
        return JacobianController()
    if name == "dls":
        return DLSController()
    if name == "dls_feedback":
        return FeedbackDLSController()
    if name == "hybrid":
        return HybridController(PolicyController.from_dir(policy))
    raise ValueError(f"unknown controller {name!r}; choose policy, jacobian, dls, dls_feedback or hybrid")
