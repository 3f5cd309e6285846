"""Online calibration: the controller's model fitted to the motion it observes, while it controls.

Every controller here keeps the nominal robot description, and on a plant whose tubes differ (the
real rig: precurvature, curved length and moduli off by up to 20 %) a model-based plan ends
centimetres off and the model's folds are not the plant's. `OnlineCalibration` collects the
(measured joints, measured tip) pairs the controller is given, and fits the tube parameters to them
with the model fit of ``ctr-calibrate`` (ctr_sim.calibration: bounded trust-region least squares,
whole samples held out to test it), with a robust loss so that samples on another equilibrium branch
than the model's (a snapped plant) do not pull the fit. `CalibratingController` wraps any controller
and hands it a model of the calibrated tubes once a fit predicts the held-out samples better than
the nominal model by `min_gain`; the joint constraints never change (no home offset is fitted).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ctr_description import Robot
from ctr_sim.calibration import CalibrationError, Result, Samples, calibrate, split
from ctr_sim.kinematics import KinematicModel, make_model
from ctr_sim.workspace import Workspace

from .control_state import ControlLimits, ControlState
from .controllers import Controller

# what a tube set differs in from its datasheet (ctr_sim.plant.PERTURBED_FIELDS); the home offsets are
# the joint constraints' reference and are calibrated on the rig with ctr-calibrate, not while moving
ONLINE_GROUPS = ("precurvature", "curved_length", "stiffness_ratio")
ALIGNED = 1.0  # rad: relative rotations of the tubes up to which they have one equilibrium (see fit)
MIN_ALIGNED = 16  # samples the first stage of a fit takes at least (the least wound ones)
# m: a sample the first stage's tubes place this far from its measured tip is on another equilibrium than
# the one a cold solve finds (or the tubes snapped), and the second stage leaves it out (see fit)
OTHER_BRANCH = 3e-3
BRANCHING_MODELS = ("cosserat",)  # models with several equilibria at one q (the others: one tip per q)


@dataclass
class FitReport:
    """One online fit: on which plant (resets before it), when (the control call; in
    BackgroundCalibration the fit's index), on how many samples, the held-out median error of the
    nominal and the fitted tubes (m), and whether the fit was adopted."""

    plant: int
    call: int
    samples: int
    median_nominal: float
    median_calibrated: float
    adopted: bool
    message: str = ""


class OnlineCalibration:
    """A bounded, seeded reservoir of observed (joints, tip) pairs and the fit of the tubes to them.

    max_samples bounds a fit's cost (one model solve per sample per residual evaluation); a reservoir
    keeps a uniform sample of everything seen, so early and late motion weigh alike. `f_scale` (m) is
    where the robust loss starts to discount a residual (a tip on another branch is centimetres off).
    """

    def __init__(self, robot: Robot, model: str, groups: tuple[str, ...] = ONLINE_GROUPS,
                 max_samples: int = 400, holdout: float = 0.25, f_scale: float = 1e-3, min_gain: float = 0.3,
                 starts: int = 4, seed: int = 0):
        if max_samples < 8:
            raise ValueError(f"max_samples must be >= 8, got {max_samples!r}")
        if not 0.0 < min_gain < 1.0:
            raise ValueError(f"min_gain must be in (0, 1), got {min_gain!r}")
        if not (np.isfinite(f_scale) and f_scale > 0):
            raise ValueError(f"f_scale must be > 0 (m), got {f_scale!r}")
        self.robot, self.model, self.groups = robot, model, tuple(groups)
        self.max_samples, self.holdout, self.f_scale, self.min_gain = int(max_samples), holdout, f_scale, min_gain
        # snapped samples make the residual piecewise: one start from the datasheet can stop in a local
        # minimum (plant 1001: 0.22 mm median held-out error from 1 start, 0.011 mm from 4)
        self.starts = int(starts)
        self._rng = np.random.default_rng(seed)
        self._q = np.zeros((0, robot.n_joints))
        self._tip = np.zeros((0, 3))
        self.seen = 0  # pairs offered to the reservoir

    @property
    def n_samples(self) -> int:
        return len(self._q)

    def copy(self) -> OnlineCalibration:
        """The same settings and samples (a snapshot a worker thread can fit while more arrive)."""
        out = OnlineCalibration(self.robot, self.model, self.groups, self.max_samples, self.holdout, self.f_scale,
                                self.min_gain, self.starts)
        out._q, out._tip, out.seen = self._q.copy(), self._tip.copy(), self.seen
        return out

    def add(self, q: np.ndarray, tip: np.ndarray) -> None:
        """Offer observed pairs (n, n_joints), (n, 3); non-finite rows are skipped (a tracker dropout)."""
        q, tip = np.atleast_2d(np.asarray(q, float)), np.atleast_2d(np.asarray(tip, float))
        ok = np.isfinite(q).all(axis=1) & np.isfinite(tip).all(axis=1)
        for qi, ti in zip(q[ok], tip[ok], strict=True):
            self.seen += 1
            if len(self._q) < self.max_samples:
                self._q = np.vstack([self._q, qi])
                self._tip = np.vstack([self._tip, ti])
                continue
            j = self._rng.integers(self.seen)  # reservoir sampling (Vitter's algorithm R)
            if j < self.max_samples:
                self._q[j], self._tip[j] = qi, ti

    def relative_rotation(self, q: np.ndarray) -> np.ndarray:
        """The largest rotation of one tube relative to another (rad, wrapped) per sample (n,)."""
        n, nb = self.robot.n_tubes, self.robot.n_base_joints
        a = q[:, nb + n:nb + 2 * n]
        d = a[:, :, None] - a[:, None, :]
        return np.max(np.abs((d + np.pi) % (2 * np.pi) - np.pi), axis=(1, 2))

    def fit(self, seed: int = 0) -> tuple[Result | None, str]:
        """The calibration on the samples so far (None and why where the data cannot give one).

        Two stages. Wound tubes (large relative rotations) have several equilibria, and which one a
        solve finds flips with the parameters: fitted on every sample from the datasheet, the
        least-squares problem has many local minima (400 random poses of ±20 % plants 1000, 1002,
        1003: held-out median errors 0.7-1.9 mm from four starts). Near-aligned tubes have one
        equilibrium that moves smoothly with the parameters, so the fit on those samples first
        (relative rotations within ALIGNED; at least MIN_ALIGNED of the least wound) finds the
        basin (the same plants: 0.000 mm from 9 to 32 such poses), and the robust fit on the
        samples goes on from there. On a model with several equilibria at one q (BRANCHING_MODELS:
        Cosserat) it leaves out the samples the first stage's tubes place more than
        OTHER_BRANCH from their tips: the tubes were on another equilibrium there than the one the
        fit's cold solves find (they follow their branch as they move). Two such poses of 346, at the
        end of a sweep on plant 1002, were enough for the fit to explain one of them by moving a fold:
        its stability measure 1.06 where the plant's is 0.39, at the 3.1 rad the demo circle winds
        tubes 2 and 3 to, and the circle snapped there. A seeded `holdout` share of the samples is
        held out from both stages (the result's `test`).
        """
        n = self.n_samples
        s = Samples(self._q.copy(), self._tip.copy(), np.arange(n), np.zeros(n))
        try:
            train, test = split(s, self.holdout, seed)
            rel = self.relative_rotation(train.q)
            k = min(max(int(np.sum(rel <= ALIGNED)), MIN_ALIGNED), len(rel))
            aligned = train.subset(np.isin(np.arange(len(rel)), np.argsort(rel, kind="stable")[:k]))
            kw = {"loss": "soft_l1", "f_scale": self.f_scale * 1e3, "holdout": 0.0, "seed": seed}  # residuals in mm
            r1 = calibrate(self.robot, aligned, self.model, self.groups, starts=self.starts, **kw)
            same = np.ones(len(train.q), dtype=bool)
            if self.model in BRANCHING_MODELS:
                off = np.linalg.norm(make_model(self.model, r1.robot).tip_position(train.q) - train.tip, axis=1)
                if np.count_nonzero(off <= OTHER_BRANCH) >= k:  # else most wound poses are off: no guide
                    same = off <= OTHER_BRANCH
            r = calibrate(r1.robot, train.subset(same), self.model, self.groups, **kw)
        except CalibrationError as exc:
            return None, str(exc)
        msg = (f"{k} aligned poses: {r1.message}; all {len(train.q)}"
               + (f" but {np.count_nonzero(~same)} on another branch" if not same.all() else "") + f": {r.message}")
        return replace(r, nominal=self.robot, test=test), msg

    def worth_adopting(self, r: Result, current: Robot | None = None) -> bool:
        """Whether the fit predicts the held-out samples by `min_gain` better than the nominal tubes, and
        better than the `current` ones (an earlier fit in use).

        Compared by the median distance, as robust as the fit: a snapped sample is far off either way.
        """
        if not len(r.test.tip):
            return False
        ec = self.median_error(r.robot, r.test)
        ok = bool(np.isfinite(ec) and ec < (1.0 - self.min_gain) * self.median_error(self.robot, r.test))
        if ok and current is not None:
            ok = ec < self.median_error(current, r.test)
        return ok

    def median_error(self, robot: Robot, s: Samples) -> float:
        """Median distance (m) of `robot`'s tips at the samples' joints from their measured tips."""
        return float(np.median(np.linalg.norm(make_model(self.model, robot).tip_position(s.q) - s.tip, axis=1)))


class CalibratingController(Controller):
    """Another controller, given a model of the tubes fitted to what it has observed (OnlineCalibration).

    The first fit runs after `first_fit` calls once `min_samples` moves have been seen, then every
    `refit_every` calls up to `max_fits` (each fit costs seconds of model solves: in policy_node it
    would run beside the control loop, not in it). Until a fit is adopted the inner controller acts
    on the model it is given. It must be the outermost wrapper: it records the measured tip as the
    plant reported it, and every inner layer (the stability guard, a model-offset tip estimate, a
    planner) then works on the calibrated tubes.
    """

    def __init__(self, inner: Controller, first_fit: int = 10, refit_every: int = 30, max_fits: int = 3,
                 min_samples: int = 60, max_samples: int = 400, min_gain: float = 0.3, seed: int = 0):
        if first_fit < 1 or refit_every < 1 or max_fits < 1:
            raise ValueError(f"first_fit, refit_every and max_fits must be >= 1, got "
                             f"{first_fit}, {refit_every}, {max_fits}")
        if not 8 <= min_samples <= max_samples:
            raise ValueError(f"need 8 <= min_samples <= max_samples, got {min_samples}, {max_samples}")
        self.min_samples = int(min_samples)
        self.inner = inner
        self.first_fit, self.refit_every, self.max_fits = int(first_fit), int(refit_every), int(max_fits)
        self.max_samples, self.min_gain, self.seed = int(max_samples), float(min_gain), int(seed)
        self.name = inner.name
        self.env_config = inner.env_config
        self.obs_tolerance = inner.obs_tolerance
        self.constrained = inner.constrained
        self.reports: list[FitReport] = []  # every fit, kept across resets (a report of the whole run)
        self._plants = 0
        self._reset_state()

    def _reset_state(self) -> None:
        self._cal: OnlineCalibration | None = None
        self._model: KinematicModel | None = None
        self._last_q: np.ndarray | None = None
        self._calls = 0
        self._next = self.first_fit  # the call the next fit is due at
        self._fits = 0  # on this plant

    @property
    def calibrated_robot(self) -> Robot | None:
        """The tubes the inner controller now acts on (None: still the nominal ones)."""
        return None if self._model is None else self._model.robot

    def _due(self) -> bool:
        return (self._calls >= self._next and self._fits < self.max_fits
                and self._cal.n_samples >= self.min_samples)

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        if self._cal is None:
            self._cal = OnlineCalibration(model.robot, model.name, max_samples=self.max_samples,
                                          min_gain=self.min_gain, seed=self.seed)
        # a row that has not moved since the last call adds nothing (a finished target waits)
        moved = (np.ones(len(state.q), bool) if self._last_q is None or self._last_q.shape != state.q.shape
                 else np.max(np.abs(state.q - self._last_q), axis=1) > 1e-9)
        self._cal.add(state.q[moved], state.tip[moved])
        self._last_q = state.q.copy()
        self._calls += 1
        if self._due():
            self._fit(model)
            self._next = self._calls + self.refit_every
        return self.inner.delta(state, self._model or model, limits)

    def _fit(self, model: KinematicModel) -> None:
        r, msg = self._cal.fit(seed=self.seed + self._fits)
        self._fits += 1
        if r is None:
            self.reports.append(FitReport(self._plants, self._calls, self._cal.n_samples, np.nan, np.nan, False,
                                          msg))
            return
        adopt = self._cal.worth_adopting(r, self.calibrated_robot)
        self.reports.append(FitReport(self._plants, self._calls, self._cal.n_samples,
                                      self._cal.median_error(self._cal.robot, r.test),
                                      self._cal.median_error(r.robot, r.test), adopt, msg))
        if adopt:
            self._model = make_model(model.name, r.robot)
            self.inner.recalibrated()

    def reset(self) -> None:
        """A new plant: the nominal tubes again, the samples forgotten (the reports are kept)."""
        self.inner.reset()
        self._plants += 1
        self._reset_state()


class CalibratedController(Controller):
    """Another controller on tubes calibrated before it runs (a calibration sweep's fit): it is handed
    their model instead of the description's. Outermost, like CalibratingController."""

    def __init__(self, inner: Controller, robot: Robot):
        self.inner, self.robot = inner, robot
        self.name, self.env_config = inner.name, inner.env_config
        self.obs_tolerance, self.constrained = inner.obs_tolerance, inner.constrained
        self._models: dict[str, KinematicModel] = {}

    def delta(self, state: ControlState, model: KinematicModel, limits: ControlLimits) -> np.ndarray:
        if model.name not in self._models:
            self._models[model.name] = make_model(model.name, self.robot)
            self.inner.recalibrated()
        return self.inner.delta(state, self._models[model.name], limits)

    def reset(self) -> None:
        self.inner.reset()


def continue_branch(new: KinematicModel, old: KinematicModel, q: np.ndarray) -> None:
    """Start `new` (refitted tubes) on the equilibrium nearest the one `old` follows at joints q (n_joints,):
    Newton from old's base twists, as StabilityGuard.rebased does for the guard. Where the tubes have two
    equilibria at q, a cold first solve of the new model can take another one than the tubes are on (where
    a calibration sweep on plant 1002 ends, the plant followed u_z(0) = -3.4 m⁻¹ there; a cold solve of it
    gives -20.8), and its predictions and folds would be another branch's. A no-op for models without
    branches."""
    if not (hasattr(new, "solve") and hasattr(old, "solve") and getattr(new, "warm_start", False)):
        return
    q = np.asarray(q, dtype=float)[None]
    twist = old.solve(q, n_points=None)
    if bool(twist.converged[0]):
        new.solve(q, initial_guess=twist.uz0, n_points=None)  # remembered: new's next single solve starts here


@dataclass
class Adoption:
    """A fit to control on: the model of the fitted tubes, its Cosserat workspace (None on other models:
    nothing plans on it) and the fit's report."""

    model: KinematicModel
    table: Any
    report: FitReport


class BackgroundCalibration:
    """OnlineCalibration for a node: samples offered from its callbacks, fits run in a worker thread
    (seconds of model solves, never in the control tick), an adopted fit handed back by `poll()`.

    A sample is kept only once the joints moved by at least half of `min_move` (n_joints; the per-step
    limits) since the last one kept: a robot holding still adds one pose, not a thousand. The first fit
    waits for `min_samples`, the next ones come `period` s apart, `max_fits` at most. `table`: also
    build the fitted tubes' Cosserat workspace (200k solves) for a controller that plans on it.
    """

    def __init__(self, robot: Robot, model: str, min_move: np.ndarray, min_samples: int = 150,
                 period: float = 20.0, max_fits: int = 3, max_samples: int = 400, table: bool = False,
                 seed: int = 0, clock: Callable[[], float] = time.monotonic):
        if not 8 <= min_samples <= max_samples:
            raise ValueError(f"need 8 <= min_samples <= max_samples, got {min_samples}, {max_samples}")
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be > 0 s, got {period!r}")
        self.cal = OnlineCalibration(robot, model, max_samples=max_samples, seed=seed)
        self.min_move = 0.5 * np.asarray(min_move, dtype=float)
        self.min_samples, self.period, self.max_fits, self.clock = int(min_samples), float(period), max_fits, clock
        self.table = bool(table)  # build the fitted tubes' Cosserat workspace too (for a planner)
        self.reports: list[FitReport] = []
        self.current: Robot | None = None  # the tubes adopted last (None: the nominal ones)
        self._lock = threading.Lock()
        self._last_q: np.ndarray | None = None
        self._worker: threading.Thread | None = None
        self._done: Adoption | FitReport | None = None
        self._next = -np.inf
        self._requested = False
        self._request_index: int | None = None  # the fit that answers request(): its index in reports

    def offer(self, q: np.ndarray, tip: np.ndarray) -> None:
        """One (joints, measured tip) pair, kept if the joints moved enough since the last one kept."""
        q = np.asarray(q, dtype=float)
        if self._last_q is not None and np.all(np.abs(q - self._last_q) < self.min_move):
            return
        self._last_q = q.copy()
        with self._lock:
            self.cal.add(q, tip)

    @property
    def busy(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    def request(self) -> None:
        """Fit at the next poll once no fit runs, whatever the period, max_fits and min_samples say (at
        least 8 poses): a calibration sweep has just ended. `answered` tells when that fit is done."""
        self._requested, self._request_index = True, None

    @property
    def answered(self) -> FitReport | None:
        """The report of the fit request() asked for, once it is done (None: not asked, or still running)."""
        k = self._request_index
        return self.reports[k] if k is not None and len(self.reports) > k else None

    def poll(self) -> Adoption | None:
        """A fit finished since the last call and adopted (else None); starts the next fit when due."""
        out = None
        if self._worker is not None and not self._worker.is_alive():
            self._worker = None
            done, self._done = self._done, None
            if isinstance(done, Adoption):
                self.reports.append(done.report)
                self.current = done.model.robot
                out = done
            elif done is not None:
                self.reports.append(done)
        due = (len(self.reports) < self.max_fits and self.clock() >= self._next
               and self.cal.n_samples >= self.min_samples)
        if self._worker is None and ((self._requested and self.cal.n_samples >= 8) or due):
            if self._requested:
                self._requested, self._request_index = False, len(self.reports)
            self._next = self.clock() + self.period
            with self._lock:
                snap = self.cal.copy()
            self._worker = threading.Thread(target=self._fit, args=(snap, len(self.reports)), daemon=True,
                                            name="online_calibration")
            self._worker.start()
        return out

    def _fit(self, cal: OnlineCalibration, k: int) -> None:
        r, msg = cal.fit(seed=k)
        if r is None:
            self._done = FitReport(0, k, cal.n_samples, np.nan, np.nan, False, msg)
            return
        adopt = cal.worth_adopting(r, self.current)
        report = FitReport(0, k, cal.n_samples, cal.median_error(cal.robot, r.test),
                           cal.median_error(r.robot, r.test), adopt, msg)
        if not adopt:
            self._done = report
            return
        model = make_model(cal.model, r.robot)
        table = Workspace.build(r.robot, cal.model) if self.table and cal.model == "cosserat" else None
        self._done = Adoption(model, table, report)

    def close(self, timeout: float = 30.0) -> None:
        """Wait for a running fit to end (a node being destroyed)."""
        if self._worker is not None:
            self._worker.join(timeout)
