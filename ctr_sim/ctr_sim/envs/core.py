"""Batched CTR reach MDP ([Thesis] §3.3.2): N independent environments stepped in one numpy call.

Every gymnasium/SB3 front end (CtrReach-v0, CtrReachGoal-v0, CtrReachVecEnv) wraps this core, so
single and batched environments share one implementation. Each environment owns its random
generator and draws from it in a fixed order (reset: domain randomisation, goal, start pose,
sensor noise; step: sensor noise), which makes N batched environments reproduce N single ones.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from ctr_description import DEFAULT_ROBOT, Robot, load_robot
from ctr_description.constraints import base_bounds, project, sample, translation_bounds
from ctr_sim.kinematics import Cosserat, KinematicModel, arc_chain, make_model
from ctr_sim.kinematics.rcm_base import shaft_transform
from ctr_sim.stability_guard import SNAP_JUMP
from ctr_sim.time_optimal import GoalConfigurations, TimeToGo

from . import rewards
from .actions import ACTION_SCALINGS, ActionScaling
from .observation import GOAL_FEATURES, JOINT_REPRESENTATIONS, ObservationSpec, Observer, branch_features
from .tolerance import ToleranceSchedule

RESET_MODES = ("last_pose", "resample")
ACTION_UNITS = ("normalised", "joint")
# which joints act ([DDPG-IK] configurations): all (full, or the tubes alone on a robot without a
# base), base (proximal: the tubes held) or tubes (distal on a robot with a base: the base held)
ACTIVE_JOINTS = ("all", "base", "tubes")
MISSED_CAPACITY = 4096  # missed episodes kept for replay_missed (the oldest go first)


@dataclass
class ReachConfig:
    """Every option of the MDP; defaults follow the [Thesis] (§3.3.2-3.3.3) unless noted."""

    robot: str | Robot = DEFAULT_ROBOT
    model: str = "constant_curvature"
    max_steps: int = 50  # step limit per episode ([Thesis] A2C episodes end at 50)
    max_translation: float = 1e-3  # |Δβ| per step (m), [Thesis] ±1 mm
    max_rotation: float = math.radians(5.0)  # |Δα| per step (rad), [Thesis] ±5°
    # RCM base (robots with an `rcm` block only): |Δψ|, |Δφ| (tilts), |Δθ| (roll) and |Δr| per step.
    # 1° of tilt moves the tip by lever x 17.5 mrad, 1.7-3.5 mm at the 0.1-0.2 m from the remote centre
    # to the tip of rcm_1tube/rcm_3tube: the order of a tube's ±1 mm / ±5° step, and the ±30° cone is
    # crossed in 60 steps. The roll turns the tubes about the shaft axis as α does, so it gets α's 5°
    # (one turn in 72 steps, within a 100-step episode). 1 mm of insertion is a tube's translation step.
    # All stay under the descriptions' speeds (0.5 rad/s, 1 rad/s, 10 mm/s) at a 10 Hz control period.
    max_base_tilt: float = math.radians(1.0)
    max_base_roll: float = math.radians(5.0)
    max_base_insertion: float = 1e-3
    active_joints: str = "all"  # all | base (proximal: tube joints held) | tubes (distal: base held)
    reward: str = "dense"  # dense (eq. 3.11), sparse (eq. 3.9), normalised ([DDPG-IK] eq. 6)
    reward_scale: float = 1000.0  # dense reward unit: 1000 -> millimetres (the [Thesis] leaves it open)
    success_bonus: float = 0.0  # b of the depth bonus b·(1 - e/δ) on success (not in the [Thesis]; 0 = off)
    tolerance: ToleranceSchedule | dict | float | None = None  # None: linear 20 -> 1 mm over 150k steps
    joint_representation: str = "proprioceptive"  # or egocentric (relative to the next inner tube)
    goal_features: str = "norm"  # norm: eq. 3.5 (|e| only); vector: e, e/|e|, log|e| (not in the [Thesis])
    error_scale: float = 0.05  # m; error features are divided by this
    roll_limit_feature: bool = False  # RCM base: also observe the roll linearly over its limits (observation.py)
    reset_mode: str = "last_pose"  # [Thesis] training: next episode starts at the last pose
    # resample mode: this share of new episodes repeats a missed one (its plant, start and goal; a miss
    # is replayed once, and goes back in if missed again), so training dwells on what it cannot yet do
    # (the misses are pooled over the batch: with it, N batched environments no longer reproduce N single ones)
    replay_missed: float = 0.0
    # an episode goes on after success to max_steps (reward as ever: 0 inside the tolerance, plus the
    # depth bonus on every step held there), so the policy learns to stay on the goal, as a deployed one
    # must: a target held still is not an episode that ends, and a policy trained only to cross δ can
    # drift out again ([Thesis] episodes end there)
    hold_on_success: bool = False
    # potential-based shaping towards the quickest goal configuration (ctr_sim.time_optimal.TimeToGo):
    # reward + w(γΦ(s') - Φ(s)), Φ = -(full-speed steps to go); the same optimal policies (Ng et al.
    # 1999), with a signal on every step for time lost. w = 0: off. shaping_gamma must be the
    # algorithm's γ (ctr-train sets it); the table holds time_shaping_samples feasible configurations
    time_shaping: float = 0.0
    shaping_gamma: float = 0.99
    time_shaping_samples: int = 2_000_000
    domain_randomisation: float = 0.0  # ±p (fraction) on precurvature, curved length and E per episode
    translation_noise: float = 0.0  # sd of Gaussian noise on measured β (m)
    rotation_noise: float = 0.0  # sd of Gaussian noise on measured α (rad)
    tip_noise: float = 0.0  # sd of Gaussian noise on the tracked tip, per axis (m)
    action_scaling: str = "fixed"  # adaptive: limits shrink as clip(|e|/d, min, 1) near the goal
    action_scale_distance: float = 0.005  # d of the adaptive scaling (m)
    min_action_scale: float = 0.02
    # snapping (Cosserat model only): penalty per step spent in an unstable equilibrium (reward units),
    # and/or end the episode there ([Thesis] §6: unstable configurations as a penalty)
    unstable_penalty: float = 0.0
    terminate_unstable: bool = False
    # Cosserat only: goals are tips of stable equilibria (det >= stability_margin, see
    # kinematics.cosserat) found by continuation from the aligned tubes, and every step follows the
    # equilibrium branch the tubes are on (Newton from the last twist); a step snaps where that branch
    # is lost or the tip jumps more than snap_jump (m; see ctr_sim.stability_guard.SNAP_JUMP)
    stability_margin: float = 0.1
    snap_jump: float = SNAP_JUMP
    snap_penalty: float = 0.0  # reward units per step that snapped (a policy that snaps its way to goals is unsafe)
    # the stability guard of policy_node inside the plant (Cosserat): a step that would snap or end under
    # stability_margin (unless it raises the measure) is halved up to 4 times, else the tubes hold;
    # a policy trained so learns to go around folds, as it must on the rig
    guard_steps: bool = False
    # Cosserat: the policy also observes the equilibrium it is on, its stability measure and base
    # twists (observation.branch_features): joints and tip alone do not tell the branch or the fold
    branch_features: bool = False
    # evaluation of controllers that compute joint increments: "joint" takes actions as Δq (m, rad)
    # as given; project_actions=False leaves commands off the constraints (the [Thesis]'s Jacobian law)
    action_units: str = "normalised"
    project_actions: bool = True
    extra: dict = field(default_factory=dict)

    @property
    def observation_spec(self) -> ObservationSpec:
        """The flat observation these options define."""
        return ObservationSpec(self.joint_representation, self.goal_features, self.error_scale,
                               roll_limit_feature=self.roll_limit_feature,
                               branch_features=self.branch_features)

    def step_limits(self, n_tubes: int, n_base_joints: int = 0) -> np.ndarray:
        """Per-step limits |Δq| (n_base + 2n,): with a base max_base_tilt for ψ, φ, max_base_roll for θ
        and max_base_insertion for r first, then max_translation for each β, max_rotation for each α."""
        base = ([self.max_base_tilt] * 2 + [self.max_base_roll, self.max_base_insertion]) if n_base_joints else []
        return np.array(base + [self.max_translation] * n_tubes + [self.max_rotation] * n_tubes)

    def active_mask(self, robot: Robot) -> np.ndarray:
        """Which of the robot's joints act (n_joints,) bool; ValueError for 'base' on a robot without one."""
        nb, nj = robot.n_base_joints, robot.n_joints
        if self.active_joints == "base" and not nb:
            raise ValueError(f"active_joints='base' (proximal) needs a robot with an rcm base; "
                             f"'{robot.name}' has none")
        mask = np.ones(nj, dtype=bool)
        if self.active_joints == "base":
            mask[nb:] = False
        elif self.active_joints == "tubes":
            mask[:nb] = False
        return mask

    @property
    def action_scaling_rule(self) -> ActionScaling:
        """How normalised actions become joint increments."""
        return ActionScaling(self.action_scaling == "adaptive", self.action_scale_distance, self.min_action_scale)

    def validate(self) -> None:
        """Raise ValueError on an unknown option value."""
        for name, value, allowed in (
            ("joint_representation", self.joint_representation, JOINT_REPRESENTATIONS),
            ("goal_features", self.goal_features, GOAL_FEATURES),
            ("reset_mode", self.reset_mode, RESET_MODES),
            ("action_scaling", self.action_scaling, ACTION_SCALINGS),
            ("action_units", self.action_units, ACTION_UNITS),
            ("reward", self.reward, rewards.KINDS),
            ("active_joints", self.active_joints, ACTIVE_JOINTS),
        ):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        if not 0.0 <= self.replay_missed < 1.0:
            raise ValueError(f"replay_missed must be in [0, 1), got {self.replay_missed!r}")
        if self.replay_missed and self.reset_mode != "resample":
            raise ValueError("replay_missed needs reset_mode='resample' (a replay sets the start pose)")
        if self.max_steps < 1 or self.max_translation <= 0 or self.max_rotation <= 0:
            raise ValueError("max_steps, max_translation and max_rotation must be positive")
        if min(self.max_base_tilt, self.max_base_roll, self.max_base_insertion) <= 0:
            raise ValueError("max_base_tilt, max_base_roll and max_base_insertion must be positive")
        if not 0.0 <= self.domain_randomisation < 1.0:
            raise ValueError("domain_randomisation must be in [0, 1)")
        if (self.unstable_penalty or self.terminate_unstable) and self.model != "cosserat":
            raise ValueError("unstable_penalty / terminate_unstable need model='cosserat' (the only model "
                             "with elastic instability)")
        if self.unstable_penalty < 0:
            raise ValueError("unstable_penalty must be >= 0")
        if self.success_bonus < 0:
            raise ValueError("success_bonus must be >= 0")
        if not isinstance(self.roll_limit_feature, bool):
            raise ValueError(f"roll_limit_feature must be true or false, got {self.roll_limit_feature!r}")
        if not (self.stability_margin >= 0 and self.snap_jump > 0 and self.snap_penalty >= 0):
            raise ValueError("stability_margin and snap_penalty must be >= 0, snap_jump > 0")
        if (self.snap_penalty or self.guard_steps or self.branch_features) and self.model != "cosserat":
            raise ValueError("snap_penalty, guard_steps and branch_features need model='cosserat' (the only "
                             "model whose tubes snap)")
        if self.time_shaping:
            if not (self.time_shaping > 0 and 0 < self.shaping_gamma <= 1 and self.time_shaping_samples >= 1000):
                raise ValueError("time_shaping must be >= 0, shaping_gamma in (0, 1], time_shaping_samples >= 1000")
            if self.model == "cosserat":
                raise ValueError("time_shaping needs a model with one tip per configuration (constant_curvature, "
                                 "dominant_stiffness): its table of goal configurations is a forward pass")
        for name in ("branch_features", "hold_on_success", "terminate_unstable"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")


class ReachCore:
    """State and dynamics of N reach environments; all arrays have a leading axis of size N."""

    def __init__(self, n_envs: int, config: ReachConfig | None = None, seed: int | None = None,
                 count_steps: bool = True, **kwargs):
        cfg = config if config is not None else ReachConfig(**kwargs)
        cfg.validate()
        self.cfg = cfg
        self.robot: Robot = cfg.robot if isinstance(cfg.robot, Robot) else load_robot(cfg.robot)
        self.model: KinematicModel = make_model(cfg.model, self.robot)
        # with an RCM base the model is RcmBaseModel; its inner tube model (q[..., nb:], frame ctr_base)
        # is what branch following and domain randomisation act on
        self.nb = self.robot.n_base_joints
        self.tube_model: KinematicModel = self.model.inner if self.nb else self.model
        self.tolerance = ToleranceSchedule.from_any(cfg.tolerance)
        self.n_envs = int(n_envs)
        self.nt = self.robot.n_tubes
        nj = self.robot.n_joints
        self.step_limits = cfg.step_limits(self.nt, self.nb)
        self.active = cfg.active_mask(self.robot)  # joints the actions move; the others stay at self.held
        self.action_size = int(self.active.sum())
        self.held = project(self.robot, self.robot.home_configuration)
        lo, hi, _, _ = translation_bounds(self.robot.distal())
        blo, bhi = base_bounds(self.robot)
        base_range = np.where(np.isfinite(bhi - blo), bhi - blo, 2 * np.pi)  # an unbounded roll: one turn
        self.joint_range = np.concatenate([base_range, hi - lo, np.full(self.nt, 2 * np.pi)])
        # bound on the workspace diameter (m), the 1/α of [DDPG-IK] eq. 6: with a base the tip lies within
        # r_max + the longest exposed length of the remote centre
        reach = float(hi[0]) + (float(bhi[3]) if self.nb else 0.0)
        self.max_distance = 2.0 * reach
        self.observer = Observer(cfg.observation_spec, self.robot)
        self.action_scaling = cfg.action_scaling_rule
        n = self.n_envs
        self.q = np.zeros((n, nj))
        self.goal = np.zeros((n, 3))
        self.tip = np.zeros((n, 3))
        self.q_meas = np.zeros((n, nj))
        self.tip_meas = np.zeros((n, 3))
        self.steps = np.zeros(n, dtype=np.int64)
        self.started = np.zeros(n, dtype=bool)
        self.total_steps = 0
        self.count_steps = count_steps  # advance total_steps by N per step (else set_total_steps drives it)
        self.rngs = [np.random.default_rng(None if seed is None else seed + i) for i in range(n)]
        self._dr = cfg.domain_randomisation > 0
        self._branches = isinstance(self.tube_model, Cosserat)  # the model has several equilibria per q
        if self._dr and not (hasattr(self.tube_model, "rule") or self._branches):
            raise ValueError(f"domain randomisation needs an arc-chain or the Cosserat model, not {cfg.model!r}")
        self.params = {
            "Lc": np.tile(self.robot.curved_lengths, (n, 1)),
            "kappa": np.tile(self.robot.precurvatures, (n, 1)),
            "EI": np.tile(self.robot.bending_stiffnesses, (n, 1)),
            "GJ": np.tile(self.robot.torsional_stiffnesses, (n, 1)),
        }
        self.uz0 = np.zeros((n, self.nt))  # Cosserat: each environment's equilibrium branch (twist at the port)
        self.stability = np.ones(n)  # Cosserat: stability measure of each environment's equilibrium
        self.guarded = np.zeros(n, dtype=bool)  # guard_steps: whose last step was cut
        self.start_q = np.zeros((n, nj))  # each episode's start pose (replay_missed)
        self.missed: deque[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]] = deque(maxlen=MISSED_CAPACITY)
        self.time_to_go: TimeToGo | None = None
        if cfg.time_shaping:
            if self.nb:
                raise ValueError("time_shaping covers the tubes' joints only, not an RCM base")
            self.time_to_go = TimeToGo(GoalConfigurations(self.robot, self.model, self.step_limits,
                                                          cfg.time_shaping_samples), n)
        self.potential = np.zeros(n)  # time_shaping: Φ of each environment's state

    # ----------------------------------------------------------------- kinematics
    def _cosserat_params(self, idx: np.ndarray) -> dict[str, np.ndarray] | None:
        """Per-environment tube parameters for Cosserat.solve (None without randomisation)."""
        if not self._dr:
            return None
        p = self.params
        return {"Lc": p["Lc"][idx], "kappa": p["kappa"][idx], "kb": p["EI"][idx], "kt": p["GJ"][idx]}

    def solve(self, q: np.ndarray, idx: np.ndarray | None = None, follow: bool = False):
        """Cosserat equilibria of q (k, n_joints) on environments idx' plants: cold (continuation from
        the aligned tubes, stable branch first) or, with follow, Newton from each environment's branch.

        With an RCM base the tubes' equilibrium depends on q[:, 4:] only (the base is rigid): the tube
        model solves those and the tip pose is carried into `rcm` ([DDPG-IK] eq. 10)."""
        idx = np.arange(self.n_envs) if idx is None else np.asarray(idx)
        q = np.asarray(q, dtype=float)
        sol = self.tube_model.solve(q[:, self.nb:], initial_guess=self.uz0[idx] if follow else None,
                                    n_points=None, params=self._cosserat_params(idx))
        if not self.nb:
            return sol
        R, origin = shaft_transform(q[:, :self.nb])  # tip from ctr_base into rcm ([DDPG-IK] eq. 10)
        return replace(sol, position=np.einsum("kij,kj->ki", R, sol.position) + origin,
                       rotation=R @ sol.rotation)  # material_rotation follows rotation

    def forward(self, q: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """Tip positions (k, 3) of configurations q (k, n_joints) of environments idx (default all).

        On the Cosserat model: the cold (stable-first) equilibrium; the plant's own steps follow
        branches instead (see step).
        """
        if self._branches:
            return self.solve(q, idx).position
        if not self._dr:
            return self.model.tip_position(q)
        idx = np.arange(self.n_envs) if idx is None else np.asarray(idx)
        out = np.empty((len(idx), 3))
        rot = np.empty((1, 3, 3))
        L = self.robot.lengths.astype(np.float64)
        for k, i in enumerate(idx):
            arc_chain.tip_frames_serial(np.ascontiguousarray(q[k : k + 1, self.nb:], dtype=np.float64), L,
                                        self.params["Lc"][i], self.params["kappa"][i], self.params["EI"][i],
                                        self.tube_model.rule, out[k : k + 1], rot)
        if self.nb:
            R, origin = shaft_transform(np.asarray(q, dtype=float)[:, :self.nb])
            out = np.einsum("kij,kj->ki", R, out) + origin
        return out

    # ----------------------------------------------------------------- life cycle
    def seed_env(self, i: int, seed: int | None) -> None:
        """Re-seed environment i's generator (as gymnasium's reset(seed=...)); its next start pose is drawn."""
        self.rngs[i] = np.random.default_rng(seed)
        self.started[i] = False

    def current_tolerance(self) -> float:
        """δ(t) at the current total step count (m)."""
        return float(self.tolerance(self.total_steps))

    def reset_envs(self, idx: np.ndarray | list[int], start: np.ndarray | None = None,
                   goal: np.ndarray | None = None) -> None:
        """Start new episodes in environments idx: new goal (and start pose), in a fixed draw order."""
        idx = np.asarray(idx, dtype=np.int64)
        cfg = self.cfg
        goal_q = np.empty((len(idx), self.robot.n_joints))
        fresh = np.zeros(len(idx), dtype=bool)
        replayed: dict[int, np.ndarray] = {}
        for k, i in enumerate(idx):
            rng = self.rngs[i]
            if (cfg.replay_missed and start is None and goal is None and self.missed
                    and rng.random() < cfg.replay_missed):
                j = int(rng.integers(len(self.missed)))
                self.missed.rotate(-j)
                q0, replayed[k], params = self.missed.popleft()
                for key, v in params.items():
                    self.params[key][i] = v
                self.q[i], fresh[k] = q0, True
                goal_q[k] = q0
                self.started[i] = True
                continue
            if self._dr:
                p = cfg.domain_randomisation
                self.params["kappa"][i] = self.robot.precurvatures * rng.uniform(1 - p, 1 + p, self.nt)
                self.params["Lc"][i] = np.minimum(self.robot.curved_lengths * rng.uniform(1 - p, 1 + p, self.nt),
                                                  self.robot.lengths)
                self.params["EI"][i] = self.robot.bending_stiffnesses * rng.uniform(1 - p, 1 + p, self.nt)
                if self._branches:
                    self.params["GJ"][i] = self.robot.torsional_stiffnesses * rng.uniform(1 - p, 1 + p, self.nt)
            if self._branches and goal is None:
                goal_q[k], sol = self._stable_draw(i, rng, "goal")
                self.goal[i] = sol.position[0]
            else:
                goal_q[k] = self._sample(rng)[0]
            if cfg.reset_mode == "resample" or not self.started[i]:
                # on the Cosserat model the tubes start at rest: in a stable equilibrium, as goals are
                self.q[i] = self._stable_draw(i, rng, "start")[0] if self._branches else self._sample(rng)[0]
                fresh[k] = True
            fresh[k] |= start is not None
            self.started[i] = True
        if goal is not None:
            self.goal[idx] = goal
        elif not self._branches:
            self.goal[idx] = self.forward(goal_q, idx)
        for k, g in replayed.items():
            self.goal[idx[k]] = g
        if start is not None:
            self.q[idx] = project(self.robot, start)
        if self._branches:
            # a new start is reached from the aligned tubes (cold); a kept pose stays on its branch,
            # on this episode's (possibly re-randomised) plant
            for rows, follow in ((idx[fresh], False), (idx[~fresh], True)):
                if rows.size:
                    sol = self.solve(self.q[rows], rows, follow=follow)
                    self.uz0[rows], self.stability[rows], self.tip[rows] = sol.uz0, sol.stability, sol.position
        else:
            self.tip[idx] = self.forward(self.q[idx], idx)
        self.start_q[idx] = self.q[idx]
        self.steps[idx] = 0
        self._measure(idx)
        if self.time_to_go is not None:
            drawn = goal_q.copy()
            drawn[list(replayed)] = np.nan  # a replayed goal's configuration is not kept
            if goal is not None:
                drawn[:] = np.nan
            self.time_to_go.set_goals(idx, self.goal[idx], drawn)
            self.potential[idx] = self._potential()[idx]

    def _sample(self, rng: np.random.Generator) -> np.ndarray:
        """One feasible q (1, n_joints) from rng, the held joints (see ReachConfig.active_joints) at
        self.held: goals of a proximal configuration are the tips the base alone reaches. The draws
        are sample()'s whatever is held, so a robot's sequence of goals keeps its random stream."""
        q = sample(self.robot, 1, rng)
        if not self.active.all():
            q[:, ~self.active] = self.held[~self.active]
        return q

    def _stable_draw(self, i: int, rng: np.random.Generator, what: str, tries: int = 50):
        """A feasible q (n_joints,) whose cold Cosserat equilibrium on environment i's plant is stable with
        margin, and that solution: the equilibrium continuation from the aligned tubes reaches (goals are
        its tips; a start is where tubes at rest can be: a rare draw's cold solve is unstable, and from
        there every path to a goal crosses a fold)."""
        for _ in range(tries):
            q = self._sample(rng)
            sol = self.solve(q, np.array([i]))
            if sol.converged[0] and sol.stability[0] >= self.cfg.stability_margin:
                return q[0], sol
        raise RuntimeError(f"no stable {what} in {tries} draws: is stability_margin "
                           f"({self.cfg.stability_margin}) too large for {self.robot.name}?")

    def _potential(self) -> np.ndarray:
        """Φ (N,) of time_shaping: minus the full-speed steps to go, 0 inside the tolerance."""
        inside = np.linalg.norm(self.goal - self.tip, axis=-1) <= self.current_tolerance()
        return np.where(inside, 0.0, -self.time_to_go(self.q))

    def _measure(self, idx: np.ndarray) -> None:
        """Noisy joint readings and tip tracking for environments idx (draws from their generators)."""
        cfg = self.cfg
        self.q_meas[idx] = self.q[idx]
        self.tip_meas[idx] = self.tip[idx]
        if cfg.translation_noise == 0 and cfg.rotation_noise == 0 and cfg.tip_noise == 0:
            return
        base_sd = [cfg.rotation_noise] * 3 + [cfg.translation_noise] if self.nb else []
        sd = np.array(base_sd + [cfg.translation_noise] * self.nt + [cfg.rotation_noise] * self.nt)
        for i in idx:
            rng = self.rngs[i]
            self.q_meas[i] = self.q[i] + sd * rng.standard_normal(self.robot.n_joints)
            self.tip_meas[i] = self.tip[i] + cfg.tip_noise * rng.standard_normal(3)

    def measured_error(self) -> np.ndarray:
        """Goal minus tracked tip (N, 3), metres."""
        return self.goal - self.tip_meas

    def action_to_delta(self, action: np.ndarray) -> np.ndarray:
        """Joint increments Δq (N, n_joints) for actions in [-1, 1]^(action_size) (the active joints, in
        q's order), bounded by the per-step limits; the held joints get 0."""
        norm = np.linalg.norm(self.measured_error(), axis=-1)
        if self.active.all():
            return self.action_scaling.to_delta(action, self.step_limits, norm)
        delta = np.zeros((action.shape[0], self.robot.n_joints))
        delta[:, self.active] = self.action_scaling.to_delta(action, self.step_limits[self.active], norm)
        return delta

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply actions to all N: returns reward, terminated, truncated and per-env info arrays."""
        if self.cfg.action_units == "joint":  # Δq of every joint; a held joint's is dropped
            delta = np.asarray(action, dtype=float).reshape(self.n_envs, self.robot.n_joints)
            if not self.active.all():
                delta = delta * self.active
        else:
            delta = self.action_to_delta(np.asarray(action, dtype=float).reshape(self.n_envs, self.action_size))
        q_new = project(self.robot, self.q + delta) if self.cfg.project_actions else self.q + delta
        if self._branches:
            q_new, sol, snapped = self._branch_step(q_new)
            self.tip = sol.position
            self.uz0 = sol.uz0
            unstable = ~sol.stable
        applied = q_new - self.q
        self.q = q_new
        if not self._branches:
            self.tip = self.forward(self.q)
            unstable = snapped = np.zeros(self.n_envs, dtype=bool)
        self._measure(np.arange(self.n_envs))
        self.steps += 1
        tol = self.current_tolerance()
        if self.count_steps:
            self.total_steps += self.n_envs
        err_meas = np.linalg.norm(self.measured_error(), axis=-1)
        err_true = np.linalg.norm(self.goal - self.tip, axis=-1)
        reward = rewards.compute(self.cfg.reward, err_meas, tol, applied, self.cfg.reward_scale,
                                 self.joint_range, self.max_distance, self.cfg.success_bonus, self.action_size)
        success = err_meas <= tol
        reward = reward - self.cfg.unstable_penalty * unstable - self.cfg.snap_penalty * snapped
        terminated = (unstable & bool(self.cfg.terminate_unstable)) | (success & (not self.cfg.hold_on_success))
        if self.time_to_go is not None:
            phi = np.where(terminated, 0.0, self._potential())  # Φ of a terminal state is 0
            reward = reward + self.cfg.time_shaping * (self.cfg.shaping_gamma * phi - self.potential)
            self.potential = phi
        truncated = (self.steps >= self.cfg.max_steps) & ~terminated
        if self.cfg.replay_missed:
            for i in np.flatnonzero(truncated & ~success):
                self.missed.append((self.start_q[i].copy(), self.goal[i].copy(),
                                    {key: v[i].copy() for key, v in self.params.items()}))
        info = {"error": err_true, "measured_error": err_meas, "tolerance": np.full(self.n_envs, tol),
                "is_success": success.copy(), "delta_q": applied, "unstable": unstable, "snapped": snapped,
                "guarded": self.guarded.copy() if self._branches else np.zeros(self.n_envs, dtype=bool)}
        return reward, terminated, truncated, info

    def _branch_step(self, q_new: np.ndarray):
        """Move every environment to q_new along its branch (one solve gives tip, stability and branch).

        With guard_steps a step that would snap, or end under stability_margin without raising the
        measure, is halved (up to 4 times) or held, so no step snaps. Returns (q, solution, snapped);
        self.guarded marks the environments whose step was cut."""
        sol = self.solve(q_new, follow=True)
        snapped = ~sol.followed | (np.linalg.norm(sol.position - self.tip, axis=-1) > self.cfg.snap_jump)
        self.guarded = np.zeros(self.n_envs, dtype=bool)
        if self.cfg.guard_steps:
            margin = self.cfg.stability_margin
            q_new = q_new.copy()
            bad = snapped | ((sol.stability < margin) & (sol.stability <= self.stability))
            self.guarded = bad.copy()
            frac = np.ones(self.n_envs)
            for _ in range(5):  # fractions 1/2, 1/4, 1/8, 1/16, then 0 (hold, always safe)
                idx = np.flatnonzero(bad)
                if idx.size == 0:
                    break
                frac[idx] = np.where(frac[idx] > 0.1, 0.5 * frac[idx], 0.0)
                q_try = self.q[idx] + frac[idx, None] * (q_new[idx] - self.q[idx])
                st = self.solve(q_try, idx, follow=True)
                snap = ~st.followed | (np.linalg.norm(st.position - self.tip[idx], axis=-1) > self.cfg.snap_jump)
                ok = (frac[idx] == 0.0) | (~snap & ((st.stability >= margin) | (st.stability > self.stability[idx])))
                good = idx[ok]
                q_new[good] = q_try[ok]
                sol.position[good], sol.uz0[good], sol.stability[good] = st.position[ok], st.uz0[ok], st.stability[ok]
                sol.converged[good] = st.converged[ok]
                bad[good] = False
            snapped = np.zeros(self.n_envs, dtype=bool)
        self.stability = sol.stability.copy()
        return q_new, sol, snapped

    # ----------------------------------------------------------------- observations
    def observation(self) -> np.ndarray:
        """Flat observation (N, d) of the measurements: joint, error and tolerance features (float32)."""
        branch = branch_features(self.stability, self.uz0) if self.cfg.branch_features else None
        return self.observer.flat(self.q_meas, self.tip_meas, self.goal, self.current_tolerance(), branch)

    @property
    def observation_size(self) -> int:
        return self.observer.size

    def goal_observation(self) -> dict[str, np.ndarray]:
        """Dict observation for HER: joints + tolerance, tracked tip and goal (in units of error_scale)."""
        return self.observer.goal_dict(self.q_meas, self.tip_meas, self.goal, self.current_tolerance())

    def goal_reward(self, achieved: np.ndarray, desired: np.ndarray, delta_q: np.ndarray | None = None) -> np.ndarray:
        """Reward for (achieved, desired) goals in observation units, as HER relabelling needs."""
        err = np.linalg.norm((np.asarray(achieved) - np.asarray(desired)) * self.cfg.error_scale, axis=-1)
        if self.cfg.reward == "normalised" and delta_q is None:
            delta_q = np.zeros((*err.shape, self.robot.n_joints))
        return rewards.compute(self.cfg.reward, err, self.current_tolerance(), delta_q, self.cfg.reward_scale,
                               self.joint_range, self.max_distance, self.cfg.success_bonus, self.action_size)
