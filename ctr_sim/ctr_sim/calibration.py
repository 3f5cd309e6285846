"""Model calibration from a recorded session: fit a robot description's uncertain parameters to tracked tips.

Pure numpy/scipy (no rclpy); ``ctr-calibrate`` (`calibrate_cli`) is the shell. The data are the
recorded joint readings and the tracked tip (``tip_pose``, already in ``ctr_base`` through the
tracker's registration). Only *still* samples are used: a tracked tip whose joint readings did not
change for `window` seconds either side of it (so the tracker's latency and the joint/tip timing
do not enter the fit); consecutive still samples at one configuration form a *dwell* (one pose).

Parameters (groups of ``--fit``), per tube, with bounds from physical plausibility:

* ``precurvature`` kappa_i (1/m): within 0.5-1.5 x the datasheet value (shape-setting tolerance of a
  heat-set NiTi curve) and below the curvature whose surface strain kappa r_o would exceed 8 %
  (the largest strain superelastic NiTi recovers; beyond it the tube would not keep its shape);
* ``curved_length`` (m): within 0.5-1.5 x nominal and at most the tube's length;
* ``stiffness_ratio``: the bending stiffness of tube i relative to tube 1, E_i/E_1 (i > 1), and
  each tube's torsional to bending modulus ratio G_i/E_i; within 0.5-2 x nominal (NiTi's modulus
  ranges from ~30 GPa martensite to ~80 GPa austenite with phase and temperature). Without external
  load only stiffness *ratios* shape the robot, so tube 1's E is kept; a torsionally rigid model
  (constant curvature) does not see G and drops it;
* ``home_offset`` (m): the base plane to limit switch distance, within ±5 mm of nominal (a mis-set
  switch or a different homing reference). Recorded translations were computed with the nominal
  offset, so the model sees beta + (h_nominal - h); the calibrated file carries h, and its
  exposed-length limits move with it (they are referenced to the switches).

A parameter that does not move any recorded tip (e.g. a curved length whose curved part never
leaves the base plane within the joint limits) is reported and not fitted.

The fit is ``scipy.optimize.least_squares`` (trust-region reflective, bounded) on the 3-D tip
residuals of the training dwells; a fraction of the dwells (`holdout`, whole dwells so no held-out
pose was seen in the fit) tests the result. Uncertainty: the covariance s^2 (J^T J)^+ of the
linearised problem at the solution, with J the residual Jacobian and s^2 the residual variance per
coordinate ([NR] §15.5; [Bates-Watts] ch. 2); it assumes independent, equal-variance residuals, so
a tracker whose noise is correlated in time makes it optimistic. The noise floor is the tracker's
own: the spread of the tracked tip about its mean within each dwell.

[NR] W. H. Press, S. A. Teukolsky, W. T. Vetterling, B. P. Flannery, Numerical Recipes, 3rd ed.,
    Cambridge University Press, 2007, §15.5 (nonlinear models, the covariance of the estimates).
[Bates-Watts] D. M. Bates, D. G. Watts, Nonlinear Regression Analysis and Its Applications,
    Wiley, 1988, ch. 2 (linear approximation inference regions).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ctr_description import Robot
from ctr_description.robot import JointLimits
from ctr_sim.kinematics import MODELS, make_model

GROUPS = ("precurvature", "curved_length", "stiffness_ratio", "home_offset")
DEFAULT_GROUPS = GROUPS
NITI_MAX_STRAIN = 0.08  # recoverable strain of superelastic NiTi
HOME_OFFSET_RANGE = 5e-3  # m either side of nominal
START_SPREAD = 0.2  # relative spread of the extra starts around nominal
FAILED_RESIDUAL = 0.1  # m: stands in for a tip the model could not compute (a non-converged solve)


class CalibrationError(ValueError):
    """The data or the request cannot give a calibration; the message says why, in one line."""


@dataclass(frozen=True)
class Samples:
    """Still samples: recorded joints (n, 2t), tracked tips (n, 3, m), dwell index (n,), times (s).

    `truth` (n, 3) is the true tip where the recording has one (a simulated plant's ground truth).
    """

    q: np.ndarray
    tip: np.ndarray
    dwell: np.ndarray
    t: np.ndarray
    truth: np.ndarray | None = None

    @property
    def n_dwells(self) -> int:
        return int(self.dwell.max()) + 1 if len(self.dwell) else 0

    def subset(self, keep: np.ndarray) -> Samples:
        """The samples where `keep` is True, dwells renumbered 0..k-1 in order."""
        _, dwell = np.unique(self.dwell[keep], return_inverse=True)
        return Samples(self.q[keep], self.tip[keep], dwell, self.t[keep],
                       None if self.truth is None else self.truth[keep])


def still_samples(js_t: np.ndarray, js_q: np.ndarray, tip_t: np.ndarray, tip_p: np.ndarray, *,
                  window: float = 0.15, tol: float = 1e-6,
                  truth_t: np.ndarray | None = None, truth_p: np.ndarray | None = None) -> Samples:
    """Pair each tracked tip with the joints when they were still for `window` s either side of it.

    `js_t` (m,) and `tip_t` (k,) are receive times (s, one clock), `js_q` (m, 2t) the joint readings,
    `tip_p` (k, 3); `tol` is the largest change of any joint (m or rad) that still counts as still.
    A dwell is a run of still samples at one configuration. `truth_*` (optional) are paired by the
    nearest time.
    """
    js_t, js_q = np.asarray(js_t, float), np.asarray(js_q, float)
    tip_t, tip_p = np.asarray(tip_t, float), np.asarray(tip_p, float)
    order = np.argsort(js_t, kind="stable")
    js_t, js_q = js_t[order], js_q[order]
    lo = np.searchsorted(js_t, tip_t - window, side="left")
    hi = np.searchsorted(js_t, tip_t + window, side="right")
    keep = np.zeros(len(tip_t), bool)
    qs = np.zeros((len(tip_t), js_q.shape[1] if js_q.ndim == 2 else 0))
    for k in range(len(tip_t)):
        a, b = lo[k], hi[k]
        # the window must be covered by readings on both sides, all equal within tol
        if a == 0 or b >= len(js_t) or b - a < 2:
            continue
        w = js_q[a - 1:b + 1]
        if np.all(np.ptp(w, axis=0) <= tol) and np.all(np.isfinite(w)):
            keep[k] = True
            qs[k] = w[len(w) // 2]
    idx = np.flatnonzero(keep)
    dwell = np.zeros(len(idx), int)
    for j in range(1, len(idx)):
        same = np.all(np.abs(qs[idx[j]] - qs[idx[j - 1]]) <= tol)
        dwell[j] = dwell[j - 1] + (0 if same else 1)
    truth = None
    if truth_t is not None and truth_p is not None and len(truth_t):
        truth_t, truth_p = np.asarray(truth_t, float), np.asarray(truth_p, float)
        o = np.argsort(truth_t, kind="stable")
        truth_t, truth_p = truth_t[o], truth_p[o]
        j = np.clip(np.searchsorted(truth_t, tip_t[idx]), 1, len(truth_t) - 1)
        j -= (tip_t[idx] - truth_t[j - 1]) < (truth_t[j] - tip_t[idx])
        truth = truth_p[j]
    return Samples(qs[idx], tip_p[idx], dwell, tip_t[idx], truth)


def noise_floor(s: Samples) -> float:
    """The tracker's noise as an RMS 3-D distance (m): the spread of the tips about their dwell means.

    The pooled within-dwell variance (each dwell loses one degree of freedom to its mean), summed
    over the three axes; this is the RMS error a perfect model would show against single samples.
    """
    if s.n_dwells == 0 or len(s.tip) <= s.n_dwells:
        return float("nan")
    ss = 0.0
    for d in range(s.n_dwells):
        x = s.tip[s.dwell == d]
        ss += float(np.sum((x - x.mean(axis=0)) ** 2))
    return float(np.sqrt(ss / (len(s.tip) - s.n_dwells)))


# --- parameters ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """One fitted quantity: `value = x * scale` for the optimiser's variable x, within [lower, upper]."""

    name: str  # e.g. "precurvature[inner]"
    group: str
    tube: int
    nominal: float
    lower: float
    upper: float
    unit: str
    scale: float
    kind: str = ""  # stiffness_ratio: "bending" (E_i/E_1) or "torsion" (G_i/E_i)


def parse_groups(text: str | Sequence[str]) -> tuple[str, ...]:
    """`--fit` as a tuple of group names; CalibrationError names an unknown one."""
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    bad = [n for n in names if n not in GROUPS]
    if bad:
        raise CalibrationError(f"unknown --fit parameter {', '.join(map(repr, bad))}; choose from {', '.join(GROUPS)}")
    if not names:
        raise CalibrationError(f"--fit names no parameter; choose from {', '.join(GROUPS)}")
    return tuple(dict.fromkeys(names))


def parameters(robot: Robot, groups: Sequence[str]) -> list[Parameter]:
    """The parameters of `groups` for `robot`, with their nominal values and plausibility bounds."""
    out: list[Parameter] = []
    tubes = robot.tubes
    for g in groups:
        for i, t in enumerate(tubes):
            if g == "precurvature" and t.precurvature > 0:
                hi = min(1.5 * t.precurvature, NITI_MAX_STRAIN / (t.outer_diameter / 2))
                out.append(Parameter(f"precurvature[{t.name}]", g, i, t.precurvature, 0.5 * t.precurvature,
                                     max(hi, t.precurvature), "1/m", t.precurvature))
            elif g == "curved_length" and t.curved_length > 0:
                out.append(Parameter(f"curved_length[{t.name}]", g, i, t.curved_length, 0.5 * t.curved_length,
                                     min(1.5 * t.curved_length, t.length), "m", t.curved_length))
            elif g == "stiffness_ratio":
                if i > 0:
                    r = t.youngs_modulus / tubes[0].youngs_modulus
                    out.append(Parameter(f"E_ratio[{t.name}/{tubes[0].name}]", g, i, r, 0.5 * r, 2 * r, "", r,
                                         "bending"))
                r = t.shear_modulus / t.youngs_modulus
                out.append(Parameter(f"G/E[{t.name}]", g, i, r, 0.5 * r, 2 * r, "", r, "torsion"))
            elif g == "home_offset" and robot.calibration is not None:
                h = robot.calibration.home_offset[i]
                hi_ex = robot.limits.exposed_length[i][1]
                # the exposed-length limits move with the switch: keep the upper one within the tube
                lower = max(h - HOME_OFFSET_RANGE, h - (t.length - hi_ex))
                out.append(Parameter(f"home_offset[{t.name}]", g, i, h, lower, h + HOME_OFFSET_RANGE, "m", 1e-3))
    if "home_offset" in groups and robot.calibration is None:
        raise CalibrationError(f"robot {robot.name!r} has no calibration section: home_offset cannot be fitted")
    return out


def apply(robot: Robot, params: Sequence[Parameter], values: np.ndarray) -> Robot:
    """The robot description with the parameters set to `values` (SI)."""
    E = [t.youngs_modulus for t in robot.tubes]
    GE = [t.shear_modulus / t.youngs_modulus for t in robot.tubes]
    kappa = [t.precurvature for t in robot.tubes]
    Lc = [t.curved_length for t in robot.tubes]
    home = list(robot.calibration.home_offset) if robot.calibration is not None else None
    for p, v in zip(params, np.asarray(values, float), strict=True):
        if p.group == "precurvature":
            kappa[p.tube] = float(v)
        elif p.group == "curved_length":
            Lc[p.tube] = float(v)
        elif p.kind == "bending":
            E[p.tube] = robot.tubes[0].youngs_modulus * float(v)
        elif p.kind == "torsion":
            GE[p.tube] = float(v)
        elif p.group == "home_offset" and home is not None:
            home[p.tube] = float(v)
    tubes = tuple(replace(t, precurvature=kappa[i], curved_length=min(Lc[i], t.length), youngs_modulus=E[i],
                          shear_modulus=GE[i] * E[i]) for i, t in enumerate(robot.tubes))
    out = replace(robot, tubes=tubes)
    if home is not None and robot.calibration is not None:
        shift = np.array(home) - np.array(robot.calibration.home_offset)
        exposed = tuple((float(max(0.0, lo - d)), float(min(hi - d, t.length)))
                        for (lo, hi), d, t in zip(robot.limits.exposed_length, shift, tubes, strict=True))
        limits = JointLimits(exposed, robot.limits.rotation, robot.limits.min_tip_gap, robot.limits.min_carriage_gap)
        out = replace(out, limits=limits, calibration=replace(robot.calibration, home_offset=tuple(home)))
    return out


def joint_shift(robot: Robot, params: Sequence[Parameter], values: np.ndarray) -> np.ndarray:
    """What to add to recorded joints to get the model's joints: h_nominal - h on the translations."""
    d = np.zeros(robot.n_joints)
    for p, v in zip(params, np.asarray(values, float), strict=True):
        if p.group == "home_offset":
            d[p.tube] = p.nominal - float(v)
    return d


def predict(robot: Robot, model: str, params: Sequence[Parameter], values: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Tips (n, 3) the model predicts for recorded joints `q` (n, 2t) with the parameters at `values`."""
    m = make_model(model, apply(robot, params, values))
    return np.asarray(m.tip_position(np.asarray(q, float) + joint_shift(robot, params, values)), float)


# --- the fit --------------------------------------------------------------------------------------------
@dataclass
class Estimate:
    """A fitted parameter: nominal, estimate and its standard uncertainty (SI)."""

    parameter: Parameter
    value: float
    sigma: float


@dataclass
class Result:
    """A calibration: the estimates, the calibrated robot, and the errors before and after (m)."""

    robot: Robot
    nominal: Robot
    model: str
    estimates: list[Estimate]
    dropped: list[str]
    train: Samples
    test: Samples
    rms: dict[str, float] = field(default_factory=dict)
    predicted: dict[str, np.ndarray] = field(default_factory=dict)
    success: bool = True
    message: str = ""
    nfev: int = 0
    max_correlation: float = 0.0


def rms(d: np.ndarray) -> float:
    """RMS 3-D distance of (n, 3) differences (m); NaN for none."""
    d = np.asarray(d, float)
    return float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))) if len(d) else float("nan")


def split(s: Samples, holdout: float, seed: int = 0) -> tuple[Samples, Samples]:
    """Training and held-out samples: a seeded `holdout` fraction of the dwells, whole, held out."""
    if not 0.0 <= holdout < 1.0:
        raise CalibrationError(f"--holdout must be in [0, 1), got {holdout:g}")
    n = s.n_dwells
    n_test = round(holdout * n) if holdout > 0 else 0
    if holdout > 0 and n_test == 0 and n >= 2:
        n_test = 1
    test_dwells = np.random.default_rng(seed).permutation(n)[:n_test]
    is_test = np.isin(s.dwell, test_dwells)
    return s.subset(~is_test), s.subset(is_test)


def calibrate(robot: Robot, samples: Samples, model: str = "constant_curvature",
              groups: Sequence[str] = DEFAULT_GROUPS, holdout: float = 0.25, seed: int = 0,
              loss: str = "linear", f_scale: float = 1.0, starts: int = 1) -> Result:
    """Fit `groups` of `robot` to the samples through `model`; CalibrationError if the data cannot."""
    if model not in MODELS:
        raise CalibrationError(f"unknown model {model!r}; choose one of {', '.join(sorted(MODELS))}")
    if samples.q.shape[1:] != (robot.n_joints,):
        raise CalibrationError(f"joints have {samples.q.shape[1:]} values per sample; {robot.name} has "
                               f"{robot.n_joints} joints")
    params = parameters(robot, groups)
    train, test = split(samples, holdout, seed)
    # evaluate the model once per dwell (a dwell's joints are one configuration)
    q_dwell = np.array([train.q[train.dwell == d][0] for d in range(train.n_dwells)]).reshape(-1, robot.n_joints)
    if len(params) == 0:
        raise CalibrationError("nothing to fit: the robot has none of the parameters asked for")
    x0 = np.array([p.nominal / p.scale for p in params])
    lb = np.array([p.lower / p.scale for p in params])
    ub = np.array([p.upper / p.scale for p in params])

    def residual(x: np.ndarray, active: np.ndarray) -> np.ndarray:
        full = x0.copy()
        full[active] = x
        tips = predict(robot, model, params, full * [p.scale for p in params], q_dwell)
        r = tips[train.dwell] - train.tip
        r[~np.isfinite(r)] = FAILED_RESIDUAL
        return (r * 1e3).ravel()  # mm

    # parameters that move no recorded tip cannot be fitted (a zero Jacobian column)
    every = np.ones(len(params), bool)
    r0 = residual(x0, every)
    sens = np.zeros(len(params))
    for j in range(len(params)):
        step = 1e-3 * (ub[j] - lb[j])
        x = x0.copy()
        x[j] = min(x0[j] + step, ub[j])
        sens[j] = np.max(np.abs(residual(x, every) - r0)) if len(r0) else 0.0
    active = sens > 1e-6  # mm for a 0.1 % of range step
    dropped = [p.name for p, a in zip(params, active, strict=True) if not a]
    n_res = 3 * len(train.tip)
    if active.sum() == 0:
        raise CalibrationError("none of the parameters asked for moves the recorded tips")
    if n_res <= active.sum() or train.n_dwells < 2:
        raise CalibrationError(f"{train.n_dwells} training dwells ({len(train.tip)} still samples) are too few "
                               f"to fit {int(active.sum())} parameters; record more poses")
    rng = np.random.default_rng(seed)
    spread = np.array([0.0 if p.group == "home_offset" else 1.0 for p in params])  # offsets start at nominal
    sol = None
    for k in range(max(starts, 1)):
        # further starts: within ±START_SPREAD of nominal (the tolerance a real tube set is expected within)
        start = x0[active] if k == 0 else np.clip(
            x0[active] + rng.uniform(-1, 1, active.sum()) * START_SPREAD * np.abs(x0[active]) * spread[active],
            lb[active], ub[active])
        s = least_squares(residual, start, bounds=(lb[active], ub[active]), args=(active,), method="trf",
                          x_scale="jac", diff_step=1e-6, xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=200,
                          loss=loss, f_scale=f_scale)
        if sol is None or s.cost < sol.cost:
            sol = s
    x = x0.copy()
    x[active] = sol.x
    values = x * np.array([p.scale for p in params])
    J = sol.jac
    dof = max(n_res - int(active.sum()), 1)
    s2 = 2.0 * sol.cost / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    ok = sd > 0
    corr = cov[np.ix_(ok, ok)] / np.outer(sd[ok], sd[ok])
    off = np.abs(corr - np.diag(np.diag(corr)))
    scales = np.array([p.scale for p in params])[active]
    estimates, k = [], 0
    for p, a, v in zip(params, active, values, strict=True):
        if a:
            estimates.append(Estimate(p, float(v), float(sd[k] * scales[k])))
            k += 1
    fitted = [p for p, a in zip(params, active, strict=True) if a]
    fitted_values = values[active]
    calibrated = apply(robot, fitted, fitted_values)
    res = Result(calibrated, robot, model, estimates, dropped, train, test, success=bool(sol.success),
                 message=str(sol.message), nfev=int(sol.nfev),
                 max_correlation=float(np.nanmax(off)) if off.size > 1 else 0.0)
    for name, part in (("train", train), ("test", test)):
        if not len(part.tip):
            continue
        for which, vals in (("nominal", np.array([p.nominal for p in fitted])), ("calibrated", fitted_values)):
            pred = predict(robot, model, fitted, vals, part.q)
            res.predicted[f"{name}_{which}"] = pred
            res.rms[f"{name}_{which}"] = rms(pred - part.tip)
            if part.truth is not None:
                res.rms[f"{name}_{which}_truth"] = rms(pred - part.truth)
        if part.truth is not None:
            res.rms[f"{name}_tracker_vs_truth"] = rms(part.tip - part.truth)
            per = [rms(res.predicted[f"{name}_calibrated"][part.dwell == d] - part.truth[part.dwell == d])
                   for d in range(part.n_dwells)]
            res.rms[f"{name}_calibrated_truth_median_dwell"] = float(np.median(per))
        res.rms[f"{name}_noise_floor"] = noise_floor(part)
    return res


def format_report(r: Result) -> str:
    """The figures ctr-calibrate prints: data, residuals before/after, estimates with uncertainty."""
    mm = 1e3
    lines = [f"model: {r.model}; {r.train.n_dwells} training dwells ({len(r.train.tip)} still samples), "
             f"{r.test.n_dwells} held out ({len(r.test.tip)})"]
    if r.dropped:
        lines.append("not fitted (no effect on the recorded tips): " + ", ".join(r.dropped))
    for part in ("train", "test"):
        if f"{part}_nominal" not in r.rms:
            continue
        label = "training" if part == "train" else "held out"
        lines.append(f"{label}: tracked tips RMS {r.rms[f'{part}_nominal'] * mm:.3f} mm nominal -> "
                     f"{r.rms[f'{part}_calibrated'] * mm:.3f} mm calibrated "
                     f"(tracker noise floor {r.rms[f'{part}_noise_floor'] * mm:.3f} mm, spread within dwells)")
        if f"{part}_nominal_truth" in r.rms:
            lines.append(f"{label}: true tips RMS {r.rms[f'{part}_nominal_truth'] * mm:.3f} mm nominal -> "
                         f"{r.rms[f'{part}_calibrated_truth'] * mm:.3f} mm calibrated "
                         f"(tracked vs true {r.rms[f'{part}_tracker_vs_truth'] * mm:.3f} mm; median dwell "
                         f"{r.rms[f'{part}_calibrated_truth_median_dwell'] * mm:.3f} mm)")
    lines.append(f"least_squares: {'converged' if r.success else 'NOT converged'} ({r.message}; {r.nfev} evaluations); "
                 f"largest parameter correlation {r.max_correlation:.2f}")
    lines.append(f"{'parameter':<28}{'nominal':>12}{'estimate':>12}{'± 1 sd':>11}  unit   change")
    for e in r.estimates:
        p = e.parameter
        f = 1e3 if p.unit == "m" else 1.0
        unit = "mm" if p.unit == "m" else p.unit or "-"
        change = (e.value - p.nominal) / p.nominal * 100 if p.nominal else float("nan")
        at_bound = " (at bound)" if np.isclose(e.value, p.lower) or np.isclose(e.value, p.upper) else ""
        lines.append(f"{p.name:<28}{p.nominal * f:>12.5g}{e.value * f:>12.5g}{e.sigma * f:>11.2g}  {unit:<5}"
                     f"{change:+7.2f} %{at_bound}")
    return "\n".join(lines)


def robot_yaml(r: Result, source: str = "") -> str:
    """The calibrated description as YAML the loader reads (a comment header records the fit)."""
    import yaml

    d = r.robot.to_dict()
    d["name"] = r.nominal.name if r.nominal.name.endswith("_calibrated") else f"{r.nominal.name}_calibrated"
    fitted = ", ".join(e.parameter.name for e in r.estimates)
    d["description"] = (f"{r.nominal.name} calibrated by ctr-calibrate for the {r.model} model"
                        + (f" from {source}" if source else "") + f"; fitted: {fitted}")
    head = [f"# Calibrated by ctr-calibrate ({r.model} model){' from ' + source if source else ''}."]
    for key, label in (("test_nominal", "held-out tracked RMS, nominal"),
                       ("test_calibrated", "held-out tracked RMS, calibrated")):
        if key in r.rms:
            head.append(f"# {label}: {r.rms[key] * 1e3:.3f} mm")
    for e in r.estimates:
        head.append(f"# {e.parameter.name}: {e.value:.6g} ± {e.sigma:.2g} (nominal {e.parameter.nominal:.6g})")
    return "\n".join(head) + "\n" + yaml.safe_dump(d, sort_keys=False)


def plot(r: Result, path: str | Path) -> None:
    """A PNG of predicted vs measured tips, per axis (nominal and calibrated), and each held-out dwell's error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    for part, marker in (("train", "."), ("test", "x")):
        s = r.train if part == "train" else r.test
        if f"{part}_nominal" not in r.predicted:
            continue
        for k, ax in enumerate(axes[:3]):
            ax.plot(s.tip[:, k] * 1e3, r.predicted[f"{part}_nominal"][:, k] * 1e3, marker, color="0.6", ms=4,
                    label=f"nominal ({part})")
            ax.plot(s.tip[:, k] * 1e3, r.predicted[f"{part}_calibrated"][:, k] * 1e3, marker,
                    color="C0" if part == "train" else "C3", ms=4, label=f"calibrated ({part})")
    for k, ax in enumerate(axes[:3]):
        lims = ax.get_xlim()
        ax.plot(lims, lims, "k-", lw=0.6)
        ax.set_xlabel(f"measured {'xyz'[k]} (mm)")
        ax.set_ylabel(f"predicted {'xyz'[k]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if len(r.test.tip):
        for which, color in (("nominal", "0.6"), ("calibrated", "C3")):
            err = np.linalg.norm(r.predicted[f"test_{which}"] - r.test.tip, axis=1)
            per = [np.sqrt(np.mean(err[r.test.dwell == d] ** 2)) * 1e3 for d in range(r.test.n_dwells)]
            axes[3].plot(range(len(per)), per, "o-", color=color, label=which)
        axes[3].axhline(r.rms["test_noise_floor"] * 1e3, color="k", ls="--", lw=0.8, label="tracker noise floor")
        axes[3].set_xlabel("held-out dwell")
        axes[3].set_ylabel("RMS error vs tracked (mm)")
        axes[3].set_yscale("log")
        axes[3].legend(fontsize=7)
        axes[3].grid(alpha=0.3)
    fig.suptitle(f"ctr-calibrate: {r.nominal.name}, {r.model} model")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["DEFAULT_GROUPS", "GROUPS", "CalibrationError", "Estimate", "Parameter", "Result", "Samples",
           "apply", "calibrate", "format_report", "joint_shift", "noise_floor", "parameters", "parse_groups",
           "plot", "predict", "rms", "robot_yaml", "split", "still_samples"]
