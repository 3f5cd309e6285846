"""Evaluation protocols of [Thesis] §4.1 (targeting, path following) and a precision protocol, batched.

The plant is a batched reach environment (EvalCore, a ReachCore) driven only through reset_envs/step,
with joint-increment actions; controllers see a ControlState of its (noisy, possibly late)
measurements and act with their own model of the nominal robot, which a PlantSpec may make differ
from the plant's (keys: ctr_sim.sources).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from ctr_description.constraints import project
from ctr_sim.envs.core import ReachConfig, ReachCore
from ctr_sim.kinematics import KinematicModel, make_model
from ctr_sim.plant import DelayLine, PlantSpec

from .control_state import ControlLimits, ControlState
from .controllers import Controller, controller_config


def error_metrics(errors_m: np.ndarray, lengths: np.ndarray | None, tolerance: float) -> dict[str, Any]:
    """Mean, sd, median, p95 and max error (mm), success rate under `tolerance`, mean length."""
    e = 1e3 * np.asarray(errors_m, dtype=float)
    out = {"n": int(e.size), "mean_error_mm": float(e.mean()), "sd_error_mm": float(e.std()),
           "median_error_mm": float(np.median(e)), "p95_error_mm": float(np.percentile(e, 95)),
           "max_error_mm": float(e.max()), "success_rate": float(np.mean(e < tolerance * 1e3)),
           "success_tolerance_mm": tolerance * 1e3}
    if lengths is not None:
        out["mean_episode_length"] = float(np.mean(lengths))
    return out


class EvalCore(ReachCore):
    """The evaluation plant, with the controller's own model and limits beside it and delayed measurements."""

    def __init__(self, n_envs: int, plant_cfg: ReachConfig, seed: int, controller_model: KinematicModel | None,
                 latency: int = 0):
        # seeded targets are drawn, never a training run's replays of its misses
        super().__init__(n_envs, replace(plant_cfg, replay_missed=0.0), seed=seed, count_steps=False)
        self.controller_model = controller_model if controller_model is not None else self.model
        self.controller_limits = ControlLimits(self.controller_model.robot, self.step_limits)
        self.delay = DelayLine(latency)
        self.snaps = np.zeros(n_envs, dtype=np.int64)  # steps that snapped (see ReachConfig.snap_jump)
        self.unstable_steps = np.zeros(n_envs, dtype=np.int64)  # steps that ended in an unstable equilibrium

    def reset_envs(self, idx, start=None, goal=None) -> None:
        """As ReachCore; a resampled start empties the delay line (the next reading is of the new pose)."""
        super().reset_envs(idx, start, goal)
        if self.cfg.reset_mode == "resample" or start is not None:
            self.delay.clear()

    def step(self, action: np.ndarray):
        """As ReachCore.step, counting snaps and unstable equilibria per environment."""
        out = super().step(action)
        self.snaps += out[3]["snapped"]
        self.unstable_steps += out[3]["unstable"]
        return out

    def snap_metrics(self) -> dict[str, Any]:
        """Snaps and unstable steps so far: totals and the share of environments with any."""
        return {"snaps": int(self.snaps.sum()), "snapped_share": float(np.mean(self.snaps > 0)),
                "unstable_steps": int(self.unstable_steps.sum())}

    def measurements(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured joints and tip as the controller receives them now (`latency` steps late)."""
        return self.delay.push(self.q_meas, self.tip_meas)


def make_core(ctrl: Controller, n: int, seed: int, env: dict[str, Any] | None = None, max_steps: int = 50,
              reset_mode: str = "resample", plant: PlantSpec | None = None) -> EvalCore:
    """An evaluation plant: the controller's observation settings, actions Δq, and the plant `plant` says.

    Without a plant spec plant and controller share one model, with no noise or randomisation. Its
    tolerance is the one a learned controller observes; the protocols stop on their own criteria.
    """
    plant = plant or PlantSpec()
    plant.validate()
    kw = {k: 0.0 for k in ("domain_randomisation", "translation_noise", "rotation_noise", "tip_noise")}
    tol = ctrl.obs_tolerance if ctrl.obs_tolerance is not None else 1e-3
    kw["tolerance"] = {"kind": "constant", "initial": tol, "final": tol, "n_steps": 0}
    kw["time_shaping"] = 0.0  # a training reward: an evaluation builds no table for it
    own = ctrl.env_config or {}
    env = {k: v for k, v in (env or {}).items() if k not in own or k == "model"}  # the controller's own win
    cfg = controller_config(ctrl, env.pop("robot", None), env.pop("model", None), **{
        **env, **kw, "reset_mode": reset_mode, "max_steps": max_steps, "action_units": "joint",
        "project_actions": ctrl.constrained})
    from ctr_description import Robot, load_robot

    nominal = cfg.robot if isinstance(cfg.robot, Robot) else load_robot(cfg.robot)
    plant_robot = plant.robot(nominal)
    plant_model = plant.model or cfg.model
    plant_cfg = replace(cfg, robot=plant_robot, model=plant_model, tip_noise=plant.tip_noise,
                        translation_noise=plant.translation_noise, rotation_noise=plant.rotation_noise)
    same = plant_robot is nominal and plant_model == cfg.model
    ctrl.reset()  # a new plant: a controller with memory (an online Jacobian) starts afresh
    return EvalCore(n, plant_cfg, seed, None if same else make_model(cfg.model, nominal), plant.latency)


def control_state(core: ReachCore, steps: np.ndarray | None = None) -> ControlState:
    """What a controller sees of the plant: measured joints and tip (late, on an EvalCore), goal, steps."""
    q, tip = core.measurements() if isinstance(core, EvalCore) else (core.q_meas.copy(), core.tip_meas.copy())
    return ControlState(q, tip, core.goal.copy(), steps=None if steps is None else steps.copy())


def _controller_side(core: ReachCore) -> tuple[KinematicModel, ControlLimits]:
    """The model and limits the controller acts with (its own on an EvalCore, the plant's otherwise)."""
    if isinstance(core, EvalCore):
        return core.controller_model, core.controller_limits
    return core.model, ControlLimits(core.robot, core.step_limits)


def apply(ctrl: Controller, core: ReachCore, active: np.ndarray, steps: np.ndarray | None = None) -> float:
    """One control step on the active environments (the others get Δq = 0); returns the controller's time (s).

    steps (N,), if given, counts the steps each environment took towards its goal and is advanced.
    """
    state = control_state(core, steps)
    model, limits = _controller_side(core)
    t0 = time.perf_counter()
    dq = ctrl.delta(state, model, limits)
    dt = time.perf_counter() - t0
    core.step(dq * active[:, None])
    if steps is not None:
        steps += active
    return dt


def run_episodes(ctrl: Controller, core: ReachCore, stop: float, max_steps: int) -> dict[str, np.ndarray]:
    """Step until each error is under `stop` or after max_steps; final errors, lengths, timing."""
    n = core.n_envs
    lengths = np.zeros(n, dtype=np.int64)
    compute = 0.0
    calls = 0
    for _ in range(max_steps):
        err = np.linalg.norm(core.goal - core.tip, axis=1)
        active = err >= stop
        if not active.any():
            break
        compute += apply(ctrl, core, active, lengths)
        calls += 1
    err = np.linalg.norm(core.goal - core.tip, axis=1)
    return {"errors": err, "lengths": lengths, "compute_s": compute, "calls": calls}


def _latency(ctrl: Controller, env: dict[str, Any] | None, seed: int, steps: int = 20,
             plant: PlantSpec | None = None) -> float:
    """Single-target controller latency per step (ms), unbatched."""
    core = make_core(ctrl, 1, seed + 999, env, plant=plant)
    core.reset_envs([0])
    t = 0.0
    for _ in range(steps):
        t += apply(ctrl, core, np.ones(1, dtype=bool))
    return 1e3 * t / steps


def targeting(ctrl: Controller, n_targets: int = 500, seed: int = 0, tolerance: float = 1e-3,
              max_steps: int = 50, env: dict[str, Any] | None = None, latency: bool = False,
              plant: PlantSpec | None = None, stop: float | None = None) -> dict[str, Any]:
    """[Thesis] targeting: n seeded targets, start resampled, stop under `tolerance` (true tip) or at max_steps.

    stop: end an episode under this error instead (m; 0: run every step), success still judged at
    `tolerance`: how far a controller gets inside the tolerance when it is not stopped on crossing it.
    """
    stop = tolerance if stop is None else stop
    if not (np.isfinite(stop) and 0 <= stop <= tolerance):
        raise ValueError(f"stop must be an error in [0, tolerance = {tolerance:g}] m, got {stop!r}")
    core = make_core(ctrl, n_targets, seed, env, max_steps, plant=plant)
    core.reset_envs(np.arange(n_targets))
    r = run_episodes(ctrl, core, stop, max_steps)
    m = error_metrics(r["errors"], r["lengths"], tolerance)
    m["stop_tolerance_mm"] = stop * 1e3
    m.update(core.snap_metrics())
    m["compute_ms_per_step_batched"] = 1e3 * r["compute_s"] / max(int(r["lengths"].sum()), 1)
    if latency:
        m["compute_ms_per_step"] = _latency(ctrl, env, seed, plant=plant)
    return {"metrics": m, "errors_m": r["errors"].tolist(), "lengths": r["lengths"].tolist()}


def precision(ctrl: Controller, n_targets: int = 500, seed: int = 0, stop: float = 1e-4, max_steps: int = 200,
              within: float = 5e-5, env: dict[str, Any] | None = None, latency: bool = False,
              plant: PlantSpec | None = None) -> dict[str, Any]:
    """Precision protocol: stop under `stop` (0.1 mm) or after 200 steps; success = within 0.05 mm."""
    core = make_core(ctrl, n_targets, seed, env, max_steps, plant=plant)
    core.reset_envs(np.arange(n_targets))
    r = run_episodes(ctrl, core, stop, max_steps)
    m = error_metrics(r["errors"], r["lengths"], within)
    m["fraction_under_stop"] = float(np.mean(r["errors"] < stop))
    m.update(core.snap_metrics())
    m["compute_ms_per_step_batched"] = 1e3 * r["compute_s"] / max(int(r["lengths"].sum()), 1)
    if latency:
        m["compute_ms_per_step"] = _latency(ctrl, env, seed, plant=plant)
    return {"metrics": m, "errors_m": r["errors"].tolist(), "lengths": r["lengths"].tolist()}


def _ik_path(core: ReachCore, q0: np.ndarray, points: np.ndarray, tol: float = 5e-5, iters: int = 60) -> bool:
    """True if constrained DLS, warm-started along the path, reaches every point within tol (reachability)."""
    from .controllers import DLSController

    dls = DLSController(damping=1e-5)
    limits = ControlLimits(core.robot, core.step_limits)
    q = q0[None].copy()
    for p in points:
        for _ in range(iters):
            tip = core.model.tip_position(q)
            if np.linalg.norm(p - tip[0]) < tol:
                break
            q = project(core.robot, q + dls.delta(ControlState(q, tip, p[None]), core.model, limits))
        else:
            return False
    return True


def make_paths(core: ReachCore, kind: str, n: int, seed: int, length: float = 0.02, radius: float = 0.01,
               spacing: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """n reachable lines (length) or circles (radius) through FK of random starts: (q0 (n,2n), waypoints (n,K,3))."""
    from ctr_description.constraints import sample

    rng = np.random.default_rng(seed)
    starts, paths = [], []
    k = round(length / spacing) + 1 if kind == "line" else round(2 * np.pi * radius / spacing) + 1
    while len(paths) < n:
        q0 = sample(core.robot, 1, rng)[0]
        p0 = core.model.tip_position(q0)
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        s = np.linspace(0.0, 1.0, k)
        if kind == "line":
            pts = p0 + np.outer(s * length, u)
        else:
            v = rng.standard_normal(3)
            v -= v.dot(u) * u
            v /= np.linalg.norm(v)
            w = np.cross(u, v)
            c = p0 - radius * v
            th = 2 * np.pi * s
            pts = c + radius * (np.outer(np.cos(th), v) + np.outer(np.sin(th), w))
        if _ik_path(core, q0, pts[1:]):
            starts.append(q0)
            paths.append(pts)
    return np.array(starts), np.array(paths)


def path_following(ctrl: Controller, kind: str = "line", n_starts: int = 10, seed: int = 0,
                   point_tolerance: float = 1e-3, steps_per_point: int = 20, env: dict[str, Any] | None = None,
                   paths: tuple[np.ndarray, np.ndarray] | None = None,
                   plant: PlantSpec | None = None) -> dict[str, Any]:
    """[Thesis] path following: from the path start, each waypoint in turn gets at least one step and
    at most steps_per_point, stopping under point_tolerance; the error is recorded when moving on."""
    # each waypoint starts where the last ended
    core = make_core(ctrl, n_starts, seed, env, reset_mode="last_pose", plant=plant)
    q0, wps = paths if paths is not None else make_paths(core, kind, n_starts, seed)
    everyone = np.arange(n_starts)
    core.reset_envs(everyone, start=q0, goal=wps[:, 0])
    errs = np.zeros(wps.shape[:2])
    achieved = np.zeros_like(wps)
    achieved[:, 0] = core.tip
    errs[:, 0] = np.linalg.norm(wps[:, 0] - core.tip, axis=1)
    compute, steps = 0.0, 0
    on_path = np.zeros(n_starts, dtype=np.int64)  # steps since the path began (the hybrid's stall rule)
    for k in range(1, wps.shape[1]):
        core.reset_envs(everyone, goal=wps[:, k])
        for j in range(steps_per_point):
            err = np.linalg.norm(core.goal - core.tip, axis=1)
            active = np.ones(n_starts, dtype=bool) if j == 0 else err >= point_tolerance
            if not active.any():
                break
            compute += apply(ctrl, core, active, on_path)
            steps += int(active.sum())
        achieved[:, k] = core.tip
        errs[:, k] = np.linalg.norm(core.goal - core.tip, axis=1)
    m = error_metrics(errs[:, 1:].ravel(), None, point_tolerance)
    m.update(core.snap_metrics())
    m["mean_error_per_run_mm"] = (1e3 * errs[:, 1:].mean(axis=1)).tolist()
    m["steps_per_waypoint"] = steps / (n_starts * (wps.shape[1] - 1))
    m["compute_ms_per_step_batched"] = 1e3 * compute / max(steps, 1)
    return {"metrics": m, "desired": wps.tolist(), "achieved": achieved.tolist()}
