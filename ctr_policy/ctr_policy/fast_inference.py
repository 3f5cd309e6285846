"""Single-state policy inference in one compiled call, for the 100 Hz control loop.

The general path (PolicyController.delta) spends ~0.1-0.3 ms per state in numpy call overhead.
`FastPolicy` does observation, normalisation, the actor MLP and action scaling for one state in a
single numba function. The observation and the action scaling are the environment's own kernels
(ctr_sim.envs.observation.observe_row, ctr_sim.envs.actions.scale_row), so the two paths cannot
drift apart. It is chosen by the policy's ObservationSpec: any flat observation with normalisation
and an MLP actor, without branch features (a Cosserat solve per state); `FastPolicy.build` returns
None otherwise and callers keep the general path.
tests/test_policy_shipped.py checks that both paths give the same joint increments.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ctr_sim.envs.actions import scale_row
from ctr_sim.envs.core import ReachConfig
from ctr_sim.envs.observation import observe_row

from .control_state import ControlLimits
from .controllers import NumpyActor, PolicyController

_ACT_CODES = {"Identity": 0, "Tanh": 1, "ReLU": 2}
_NO_PREFIX = np.zeros(0)


@nb.njit(cache=True)
def _step(prefix, q, tip, goal, lengths, lin_lo, lin_span, egocentric, vector, error_scale, tol_feature, size,
          mean, inv_std, clip_obs, weights, biases, acts, step_limits, adaptive, scale_distance,
          min_scale):  # pragma: no cover - numba
    # prefix: features before the tubes' (an RCM base's, ctr_sim.envs.observation.base_features); q: the tubes'
    k = prefix.shape[0]
    obs = np.empty(size)
    obs[:k] = prefix
    tail = np.empty(size - k)
    observe_row(tail, q, tip, goal, lengths, lin_lo, lin_span, egocentric, vector, error_scale, tol_feature)
    obs[k:] = tail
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
    e0, e1, e2 = goal[0] - tip[0], goal[1] - tip[1], goal[2] - tip[2]
    dq = np.empty(h.shape[0])
    scale_row(dq, h, step_limits, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2), adaptive, scale_distance, min_scale)
    return dq


class FastPolicy:
    """One-state joint increment of a PolicyController on its robot and limits, compiled end to end."""

    def __init__(self, ctrl: PolicyController, limits: ControlLimits):
        actor: NumpyActor = ctrl.actor
        observer = ctrl.observer(limits.robot)
        spec, sc = observer.spec, observer.scaling
        self.observer = observer
        self.nb = observer.nb
        self.obs_args = (sc.lengths, sc.lin_lo, sc.lin_span, spec.egocentric, spec.vector, float(spec.error_scale),
                         float(spec.tolerance_feature(ctrl.tolerance)), observer.size)
        self.active = ReachConfig(active_joints=ctrl.active_joints).active_mask(limits.robot)
        self.n_joints = limits.robot.n_joints
        mean, var = ctrl.norm.flat_stats()
        self.mean = mean
        self.inv_std = 1.0 / np.sqrt(var + ctrl.norm.epsilon)
        self.clip_obs = float(ctrl.norm.clip_obs)
        self.weights = nb.typed.List([np.ascontiguousarray(W) for W, _, _ in actor.layers])
        self.biases = nb.typed.List([np.ascontiguousarray(b) for _, b, _ in actor.layers])
        self.acts = np.array([_ACT_CODES[a] for _, _, a in actor.layers], dtype=np.int64)
        self.step_limits = np.ascontiguousarray(limits.step[self.active], dtype=np.float64)
        self.scaling = ctrl.scaling

    @classmethod
    def build(cls, ctrl, limits: ControlLimits) -> FastPolicy | None:
        """A FastPolicy when ctrl's observation spec (flat, normalised) and network are ones it reproduces."""
        ok = (isinstance(ctrl, PolicyController) and ctrl.actor is not None and not ctrl.spec.goal_conditioned
              and not ctrl.spec.branch_features  # those need a Cosserat solve per tick: the general path
              and ctrl.norm is not None and ctrl.norm.norm_obs and ctrl.norm.flat_stats() is not None
              and all(a in _ACT_CODES for _, _, a in ctrl.actor.layers))
        return cls(ctrl, limits) if ok else None

    def delta(self, q: np.ndarray, tip: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Joint increment Δq (n_joints,) for one measured state and goal; held joints (a proximal policy's
        tubes, a distal one's base) get 0."""
        s = self.scaling
        q = np.ascontiguousarray(q, dtype=np.float64)
        if self.nb:  # float32 like the training-time observation, as the general path does
            prefix = self.observer._base(q[None]).astype(np.float32).astype(np.float64)[0]
        else:
            prefix = _NO_PREFIX
        d = _step(prefix, q[self.nb:], np.ascontiguousarray(tip, dtype=np.float64),
                  np.ascontiguousarray(goal, dtype=np.float64), *self.obs_args, self.mean, self.inv_std,
                  self.clip_obs, self.weights, self.biases, self.acts, self.step_limits, s.adaptive,
                  float(s.distance), float(s.min_scale))
        if self.active.all():
            return d
        out = np.zeros(self.n_joints)
        out[self.active] = d
        return out
