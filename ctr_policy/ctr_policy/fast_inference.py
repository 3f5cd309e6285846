"""Single-state policy inference in one compiled call, for the 100 Hz control loop.

The batched reach core builds observations with many small numpy operations, which is right for
training (thousands of environments) but costs ~0.1-0.3 ms for one state, most of it call
overhead. `FastPolicy` does observation, normalisation, the actor MLP and action scaling for one
state in a single numba function. It supports the observation the shipped policy uses
(proprioceptive joints, vector goal features, tolerance feature); `FastPolicy.build` returns None
for anything else and callers keep the general path. tests/test_policy_shipped.py checks that
both paths give the same joint increments.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .controllers import NumpyActor, PolicyController

_ACT_CODES = {"Identity": 0, "Tanh": 1, "ReLU": 2}


@nb.njit(cache=True)
def _step(q, tip, goal, lengths, lo, hi, error_scale, tol_feature, mean, inv_std, clip_obs,
          weights, biases, acts, step_limits, adaptive, scale_distance, min_scale):  # pragma: no cover - numba
    nt = lengths.shape[0]
    obs = np.empty(3 * nt + 8)
    for i in range(nt):
        ell = q[i] + lengths[i]
        obs[3 * i] = math.cos(q[nt + i])
        obs[3 * i + 1] = math.sin(q[nt + i])
        obs[3 * i + 2] = 2.0 * (ell - lo[i]) / max(hi[i] - lo[i], 1e-12) - 1.0
    e0, e1, e2 = goal[0] - tip[0], goal[1] - tip[1], goal[2] - tip[2]
    norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    k = 3 * nt
    obs[k], obs[k + 1], obs[k + 2] = e0 / error_scale, e1 / error_scale, e2 / error_scale
    obs[k + 3], obs[k + 4], obs[k + 5] = e0 / (norm + 1e-5), e1 / (norm + 1e-5), e2 / (norm + 1e-5)
    obs[k + 6] = math.log10(max(norm, 1e-6) / 1e-3) / 2.0
    obs[k + 7] = tol_feature
    # training-time observations are float32: round the same way before normalising
    h = np.empty(obs.shape[0])
    for j in range(obs.shape[0]):
        z = (np.float64(np.float32(obs[j])) - mean[j]) * inv_std[j]
        h[j] = np.float64(np.float32(min(max(z, -clip_obs), clip_obs)))
    for layer in range(len(weights)):
        W = weights[layer]
        b = biases[layer]
        out = b.copy()
        for r in range(W.shape[0]):
            hr = h[r]
            if hr != 0.0:
                for c in range(W.shape[1]):
                    out[c] += hr * W[r, c]
        if acts[layer] == 1:
            for c in range(out.shape[0]):
                out[c] = math.tanh(out[c])
        elif acts[layer] == 2:
            for c in range(out.shape[0]):
                out[c] = max(out[c], 0.0)
        h = out
    s = 1.0
    if adaptive:
        s = min(max(norm / scale_distance, min_scale), 1.0)
    dq = np.empty(h.shape[0])
    for j in range(h.shape[0]):
        dq[j] = min(max(h[j], -1.0), 1.0) * step_limits[j] * s
    return dq


class FastPolicy:
    """One-state joint increment of a PolicyController, compiled end to end."""

    def __init__(self, ctrl: PolicyController, core):
        actor: NumpyActor = ctrl.actor
        cfg = core.cfg
        self.core = core
        self.lengths = core.robot.lengths.astype(np.float64)
        self.lo, self.hi = core._lo.astype(np.float64), core._hi.astype(np.float64)
        self.error_scale = float(cfg.error_scale)
        self.tol_feature = float(core.tolerance_feature()[0, 0])
        self.mean = np.asarray(ctrl.norm["mean"], dtype=np.float64)
        self.inv_std = 1.0 / np.sqrt(np.asarray(ctrl.norm["var"], dtype=np.float64) + float(ctrl.norm["epsilon"]))
        self.clip_obs = float(ctrl.norm["clip_obs"])
        self.weights = nb.typed.List([np.ascontiguousarray(W) for W, _, _ in actor.layers])
        self.biases = nb.typed.List([np.ascontiguousarray(b) for _, b, _ in actor.layers])
        self.acts = np.array([_ACT_CODES[a] for _, _, a in actor.layers], dtype=np.int64)
        self.step_limits = core.step_limits.astype(np.float64)
        self.adaptive = cfg.action_scaling == "adaptive"
        self.scale_distance = float(cfg.action_scale_distance)
        self.min_scale = float(cfg.min_action_scale)

    @classmethod
    def build(cls, ctrl, core) -> FastPolicy | None:
        """A FastPolicy when ctrl's observation and network are ones it reproduces, else None."""
        cfg = core.cfg
        ok = (isinstance(ctrl, PolicyController) and ctrl.actor is not None and ctrl.norm is not None
              and ctrl.norm.get("norm_obs", True) and "mean" in ctrl.norm
              and cfg.joint_representation == "proprioceptive" and cfg.goal_features == "vector"
              and core.observation_size == 3 * core.nt + 8 and not core._dr
              and all(a in _ACT_CODES for _, _, a in ctrl.actor.layers))
        return cls(ctrl, core) if ok else None

    def delta(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Joint increment Δq (2n,) for one measured state and goal."""
        return _step(np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(tip, dtype=np.float64),
                     np.ascontiguousarray(goal, dtype=np.float64), self.lengths, self.lo, self.hi,
                     self.error_scale, self.tol_feature, self.mean, self.inv_std, self.clip_obs, self.weights,
                     self.biases, self.acts, self.step_limits, self.adaptive, self.scale_distance, self.min_scale)
