"""numba kernels of the torsionally compliant Cosserat-rod CTR model (Rucker/Webster 2010; Dupont 2010).

Frames. The backbone frame R(s) is the zero-twist (Bishop) frame of the centreline, R(0) = I in
`ctr_base`: R' = R [u]x with backbone curvature u = (u_x, u_y, 0). This is the frame the
constant-curvature model chains its arcs in, so both models agree in the torsionally rigid limit.
Tube i's material frame is R(s) Rz(psi_i(s)), so psi_i is the angle of tube i about the backbone
tangent and u_iz = psi_i' is its twist. With u*_i = (0, kappa_i, 0) in its material frame (the
contract's convention: a lone tube at alpha = 0 bends toward +x) and no external load:

  u_xy   = sum_j k_jb Rz(psi_j) u*_j / sum_j k_jb       (tubes present, u*_j = 0 on straight parts)
         = (-Y, X),  X = sum_j a_j cos psi_j,  Y = sum_j a_j sin psi_j,  a_j = k_jb kappa_j / K
  u_iz'  = (k_ib/k_it)(u_ix u*_iy - u_iy u*_ix) = b_i (sin psi_i X - cos psi_i Y),  b_i = k_ib kappa_i / k_it
  psi_i' = u_iz

with u_i,xy = Rz(-psi_i) u_xy tube i's bending curvature in its own frame. Boundary conditions:
psi_i(0) = alpha_i - beta_i u_iz(0) (straight, load-free transmission from the actuator at
s = beta_i to the port), u_iz = 0 at each tube's distal end. After its tip a tube's state is frozen,
so its residual is read at the end of the integration. Sum_i k_it u_iz is conserved exactly by every
RK4 stage (sum_i k_ib kappa_i (...) = K (Y X - X Y) = 0), so it is zero everywhere once the tip
conditions hold.

Shooting: unknowns v = u_z(0) (n), residual r(v) = u_iz(tip_i) (n), Jacobian dr/dv from the
variational equations integrated with the same RK4 scheme (the exact derivative of the discrete
map, so Newton converges quadratically to the discrete solution). Stability: det(dr/dv), which
equals det(d alpha / d psi(L)) (= det d psi(beta)/d psi(L) of Ha/Park/Dupont 2016, Gilbert/Hendrick/
Webster 2016): the twist equations are Hamiltonian, so the map (psi(0), k_t u_z(0)) -> each tube's
state at its own tip preserves volume, and the Schur complement identity gives
det(d psi_tip/d alpha on the solution set) = 1 / det(dr/dv). Positive: stable (no conjugate point);
it crosses zero where the robot snaps. It is 1 for straight or torsionally rigid tubes.
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba as nb
import numpy as np

from ctr_description import Robot

from .arc_chain import _segments
from .base import KinematicModel, TipPose

# status flags of a solve
OK = 0
NOT_CONVERGED = 1


@nb.njit(cache=True)
def _coeffs(pts, m, beta, L, Lc, kappa, kb, kt, pres, a, b):  # pragma: no cover - numba
    """Per segment k in [pts[k], pts[k+1]]: tube present (1/0), a_j, b_j (zero where not curved)."""
    n = beta.shape[0]
    for k in range(m - 1):
        mid = 0.5 * (pts[k] + pts[k + 1])
        K = 0.0
        for j in range(n):
            tip = beta[j] + L[j]
            if tip > mid:
                pres[k, j] = 1.0
                K += kb[j]
            else:
                pres[k, j] = 0.0
        for j in range(n):
            tip = beta[j] + L[j]
            if pres[k, j] > 0.0 and mid > tip - Lc[j] and K > 0.0:
                a[k, j] = kb[j] * kappa[j] / K
                b[k, j] = kb[j] * kappa[j] / kt[j]
            else:
                a[k, j] = 0.0
                b[k, j] = 0.0


@nb.njit(cache=True)
def _rhs(y, Y, nd, n, k, pres, a, b, lam, cs, sn, dy, dY):  # pragma: no cover - numba
    """Twist state y = [psi, u_z] and nd sensitivity rows Y (nd, 2n) -> derivatives; returns (X, Y)."""
    X = 0.0
    Yv = 0.0
    for j in range(n):
        if a[k, j] != 0.0:
            c = np.cos(y[j])
            s = np.sin(y[j])
            cs[j] = c
            sn[j] = s
            X += a[k, j] * c
            Yv += a[k, j] * s
    for i in range(n):
        dy[i] = y[n + i] * pres[k, i]
        if b[k, i] != 0.0:
            dy[n + i] = lam * b[k, i] * (sn[i] * X - cs[i] * Yv)
        else:
            dy[n + i] = 0.0
    for d in range(nd):
        dX = 0.0
        dYv = 0.0
        for j in range(n):
            if a[k, j] != 0.0:
                dX -= a[k, j] * sn[j] * Y[d, j]
                dYv += a[k, j] * cs[j] * Y[d, j]
        for i in range(n):
            dY[d, i] = Y[d, n + i] * pres[k, i]
            if b[k, i] != 0.0:
                dY[d, n + i] = lam * b[k, i] * (Y[d, i] * (cs[i] * X + sn[i] * Yv) + sn[i] * dX - cs[i] * dYv)
            else:
                dY[d, n + i] = 0.0
    return X, Yv


@nb.njit(cache=True)
def _shoot(v, alpha, beta, pts, m, pres, a, b, lam, steps, nd, y, Y, ws, Ws, cs, sn):  # pragma: no cover
    """Integrate the twist IVP from u_z(0) = v; leaves the end state in y (2n) and Y (nd, 2n)."""
    n = v.shape[0]
    nn = 2 * n
    for i in range(n):
        y[i] = alpha[i] - beta[i] * v[i]
        y[n + i] = v[i]
    for d in range(nd):
        for i in range(nn):
            Y[d, i] = 0.0
        Y[d, d] = -beta[d]
        Y[d, n + d] = 1.0
    # ws rows: 0 yt, 1..4 k1..k4 ; Ws[0] Yt, Ws[1..4] K1..K4
    for k in range(m - 1):
        ds = pts[k + 1] - pts[k]
        if ds <= 0.0:
            continue
        ncurved = 0
        for j in range(n):
            if b[k, j] != 0.0:
                ncurved += 1
        if ncurved <= 1:
            # no twist coupling (one curved tube: sin(psi_j - psi_j) = 0): u_z constant, psi linear, exactly
            for i in range(n):
                y[i] += ds * pres[k, i] * y[n + i]
                for d in range(nd):
                    Y[d, i] += ds * pres[k, i] * Y[d, n + i]
            continue
        h = ds / steps
        for _ in range(steps):
            _rhs(y, Y, nd, n, k, pres, a, b, lam, cs, sn, ws[1], Ws[1])
            for i in range(nn):
                ws[0, i] = y[i] + 0.5 * h * ws[1, i]
            for d in range(nd):
                for i in range(nn):
                    Ws[0, d, i] = Y[d, i] + 0.5 * h * Ws[1, d, i]
            _rhs(ws[0], Ws[0], nd, n, k, pres, a, b, lam, cs, sn, ws[2], Ws[2])
            for i in range(nn):
                ws[0, i] = y[i] + 0.5 * h * ws[2, i]
            for d in range(nd):
                for i in range(nn):
                    Ws[0, d, i] = Y[d, i] + 0.5 * h * Ws[2, d, i]
            _rhs(ws[0], Ws[0], nd, n, k, pres, a, b, lam, cs, sn, ws[3], Ws[3])
            for i in range(nn):
                ws[0, i] = y[i] + h * ws[3, i]
            for d in range(nd):
                for i in range(nn):
                    Ws[0, d, i] = Y[d, i] + h * Ws[3, d, i]
            _rhs(ws[0], Ws[0], nd, n, k, pres, a, b, lam, cs, sn, ws[4], Ws[4])
            h6 = h / 6.0
            for i in range(nn):
                y[i] += h6 * (ws[1, i] + 2.0 * ws[2, i] + 2.0 * ws[3, i] + ws[4, i])
            for d in range(nd):
                for i in range(nn):
                    Y[d, i] += h6 * (Ws[1, d, i] + 2.0 * Ws[2, d, i] + 2.0 * Ws[3, d, i] + Ws[4, d, i])


@nb.njit(cache=True)
def _lu_solve(J, r, dx, LU, piv):  # pragma: no cover - numba
    """Solve J dx = -r by LU with partial pivoting; returns det(J) (0 when singular)."""
    n = r.shape[0]
    for i in range(n):
        piv[i] = i
        for j in range(n):
            LU[i, j] = J[i, j]
    det = 1.0
    for c in range(n):
        p = c
        best = abs(LU[c, c])
        for i in range(c + 1, n):
            if abs(LU[i, c]) > best:
                best = abs(LU[i, c])
                p = i
        if best == 0.0 or not np.isfinite(best):
            return 0.0
        if p != c:
            det = -det
            for j in range(n):
                t = LU[c, j]
                LU[c, j] = LU[p, j]
                LU[p, j] = t
            t2 = piv[c]
            piv[c] = piv[p]
            piv[p] = t2
        det *= LU[c, c]
        for i in range(c + 1, n):
            f = LU[i, c] / LU[c, c]
            LU[i, c] = f
            for j in range(c + 1, n):
                LU[i, j] -= f * LU[c, j]
    for i in range(n):
        s = -r[piv[i]]
        for j in range(i):
            s -= LU[i, j] * dx[j]
        dx[i] = s
    for i in range(n - 1, -1, -1):
        s = dx[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * dx[j]
        dx[i] = s / LU[i, i]
    return det


@nb.njit(cache=True)
def _det(J, LU):  # pragma: no cover - numba
    n = J.shape[0]
    r = np.zeros(n)
    dx = np.empty(n)
    piv = np.empty(n, dtype=np.int64)
    return _lu_solve(J, r, dx, LU, piv)


@nb.njit(cache=True)
def _residual(v, alpha, beta, pts, m, pres, a, b, lam, steps, y, Y, ws, Ws, cs, sn, r, J):  # pragma: no cover
    """r = u_z at each tube's tip, J = dr/dv; returns |r|_2 (inf if not finite)."""
    n = v.shape[0]
    _shoot(v, alpha, beta, pts, m, pres, a, b, lam, steps, n, y, Y, ws, Ws, cs, sn)
    s = 0.0
    for i in range(n):
        r[i] = y[n + i]
        s += r[i] * r[i]
        for d in range(n):
            J[i, d] = Y[d, n + i]
    s = np.sqrt(s)
    if not np.isfinite(s):
        return np.inf
    return s


@nb.njit(cache=True)
def _newton(v, alpha, beta, pts, m, pres, a, b, lam, steps, tol, maxit, y, Y, ws, Ws, cs, sn,
            r, J, LU, piv, dx, vt, rt, Jt):  # pragma: no cover - numba
    """Damped Newton (backtracking on |r|_2) from v, in place. Returns (converged, |r|_inf, det J, evals)."""
    n = v.shape[0]
    rn = _residual(v, alpha, beta, pts, m, pres, a, b, lam, steps, y, Y, ws, Ws, cs, sn, r, J)
    evals = 1
    for _ in range(maxit):
        rmax = 0.0
        for i in range(n):
            rmax = max(rmax, abs(r[i]))
        if rmax <= tol:
            return True, rmax, _det(J, LU), evals
        if not np.isfinite(rn):
            return False, np.inf, 0.0, evals
        det = _lu_solve(J, r, dx, LU, piv)
        if det == 0.0:
            return False, rmax, 0.0, evals
        t = 1.0
        accepted = False
        for _ls in range(12):
            for i in range(n):
                vt[i] = v[i] + t * dx[i]
            rtn = _residual(vt, alpha, beta, pts, m, pres, a, b, lam, steps, y, Y, ws, Ws, cs, sn, rt, Jt)
            evals += 1
            if rtn < (1.0 - 1e-4 * t) * rn or rtn <= tol:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            return False, rmax, _det(J, LU), evals
        for i in range(n):
            v[i] = vt[i]
            r[i] = rt[i]
            for j in range(n):
                J[i, j] = Jt[i, j]
        rn = rtn
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, abs(r[i]))
    return rmax <= tol, rmax, _det(J, LU), evals


@nb.njit(cache=True)
def _alpha_continuation(v, alpha, beta, kb, pts, m, pres, a, b, steps, tol, maxit, y, Y, ws, Ws, cs, sn,
                        r, J, LU, piv, dx, vt, rt, Jt, at, dal, vp, vc):  # pragma: no cover - numba
    """Rotate the tubes from aligned (unique solution v = 0) to alpha along a stable branch.

    Path: alpha_i(t) = alpha_r + t wrap(alpha_i - alpha_r), t: 0 -> 1, r the stiffest tube in bending,
    so every relative rotation goes the short way round (the history of assembling the tubes aligned
    and turning them). Secant predictor, Newton corrector; a step is accepted only if it converges
    with det > 0, so the path never crosses onto an unstable branch. Returns as _newton.
    """
    n = v.shape[0]
    ref = 0
    for j in range(n):
        if kb[j] > kb[ref]:
            ref = j
    for j in range(n):
        d = (alpha[j] - alpha[ref]) % (2.0 * np.pi)
        dal[j] = d - 2.0 * np.pi if d > np.pi else d
        v[j] = 0.0
        vp[j] = 0.0
    t = 0.0
    tp = -1.0
    dt = 0.34
    evals = 0
    res = 0.0
    det = 1.0
    for _ in range(64):
        if t >= 1.0:
            return True, res, det, evals
        tt = min(1.0, t + dt)
        for j in range(n):
            at[j] = alpha[ref] + tt * dal[j]
            vc[j] = v[j]
            if tp >= 0.0:
                vc[j] += (tt - t) / (t - tp) * (v[j] - vp[j])
        ok, res2, det2, ev = _newton(vc, at, beta, pts, m, pres, a, b, 1.0, steps, tol, maxit,
                                     y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt)
        evals += ev
        if ok and det2 > 0.0:
            for j in range(n):
                vp[j] = v[j]
                v[j] = vc[j]
            tp = t
            t = tt
            res = res2
            det = det2
            dt = min(0.5, 1.5 * dt)
        else:
            dt *= 0.25
            if dt < 1e-3:
                return False, res2, det2, evals
    return t >= 1.0, res, det, evals


@nb.njit(cache=True)
def _lambda_continuation(v, alpha, beta, pts, m, pres, a, b, steps, tol, maxit, y, Y, ws, Ws, cs, sn,
                         r, J, LU, piv, dx, vt, rt, Jt, vc):  # pragma: no cover - numba
    """Continuation in the torsional coupling lam (b -> lam b): lam = 0 is the torsionally rigid robot,
    whose solution v = 0 is exact. Returns as _newton (residual of the full problem if it stalls)."""
    n = v.shape[0]
    v[:] = 0.0
    lam = 0.0
    dlam = 0.25
    evals = 0
    res = 0.0
    det = 1.0
    for _ in range(64):
        if lam >= 1.0:
            return True, res, det, evals
        lt = min(1.0, lam + dlam)
        for i in range(n):
            vc[i] = v[i]
        ok2, res2, det2, ev = _newton(vc, alpha, beta, pts, m, pres, a, b, lt, steps, tol, maxit,
                                      y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt)
        evals += ev
        if ok2:
            lam = lt
            for i in range(n):
                v[i] = vc[i]
            res = res2
            det = det2
            dlam = min(0.5, 2.0 * dlam)
        else:
            dlam *= 0.25
            if dlam < 1e-3:
                break
    if lam >= 1.0:
        return True, res, det, evals
    _residual(v, alpha, beta, pts, m, pres, a, b, 1.0, steps, y, Y, ws, Ws, cs, sn, r, J)
    res = 0.0
    for i in range(n):
        res = max(res, abs(r[i]))
    return False, res, _det(J, LU), evals + 1


@nb.njit(cache=True)
def _solve_twist(beta, alpha, L, Lc, kappa, kb, kt, steps, coarse, tol, maxit, guess, use_guess,
                 v_out):  # pragma: no cover - numba
    """Shooting solve of one configuration; v_out <- u_z(0). Returns (status, |r|_inf, det, evals).

    Order of attempts: Newton from the guess (if any); then, cold, Newton from v = 0 (the torsionally
    rigid solution's twist), continuation in alpha from the aligned tubes (see _alpha_continuation),
    continuation in the torsional coupling (see _lambda_continuation). The cold attempts run first on
    a coarse grid (`coarse` RK4 steps per segment, cheap) and are polished by Newton on the full grid;
    only if that fails do they run on the full grid. The first converged, stable (det > 0) result
    wins; failing that the first converged one, failing that the smallest residual.
    """
    n = beta.shape[0]
    nn = 2 * n
    pts = np.empty(2 * n + 2)
    m = _segments(beta, L, Lc, pts)
    pres = np.empty((2 * n + 1, n))
    a = np.empty((2 * n + 1, n))
    b = np.empty((2 * n + 1, n))
    _coeffs(pts, m, beta, L, Lc, kappa, kb, kt, pres, a, b)
    y = np.empty(nn)
    Y = np.empty((n, nn))
    ws = np.empty((5, nn))
    Ws = np.empty((5, n, nn))
    cs = np.empty(n)
    sn = np.empty(n)
    r = np.empty(n)
    J = np.empty((n, n))
    LU = np.empty((n, n))
    piv = np.empty(n, dtype=np.int64)
    dx = np.empty(n)
    vt = np.empty(n)
    rt = np.empty(n)
    Jt = np.empty((n, n))
    v = np.empty(n)
    vc = np.empty(n)
    best_v = np.zeros(n)
    best_rank = 3  # 0 converged+stable, 1 converged, 2 not converged
    best_res = np.inf
    best_det = 0.0
    best_level = -1
    evals = 0
    at = np.empty(n)
    dal = np.empty(n)
    vp = np.empty(n)
    for level in range(3):
        # level 0: Newton from the guess at full resolution; 1: the cold attempts on a coarse grid
        # (then polished at full resolution); 2: the cold attempts at full resolution
        if level == 0 and not use_guess:
            continue
        if level == 1 and coarse >= steps:
            continue
        st = coarse if level == 1 else steps
        tl = max(tol, 1e-7) if level == 1 else tol
        for attempt in range(3):
            if level == 0:
                if attempt > 0:
                    break
                for i in range(n):
                    v[i] = guess[i]
                ok, res, det, ev = _newton(v, alpha, beta, pts, m, pres, a, b, 1.0, st, tl, maxit,
                                           y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt)
            elif attempt == 0:
                v[:] = 0.0
                ok, res, det, ev = _newton(v, alpha, beta, pts, m, pres, a, b, 1.0, st, tl, maxit,
                                           y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt)
            elif attempt == 1:
                ok, res, det, ev = _alpha_continuation(v, alpha, beta, kb, pts, m, pres, a, b, st, tl, maxit,
                                                       y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt,
                                                       at, dal, vp, vc)
            else:
                ok, res, det, ev = _lambda_continuation(v, alpha, beta, pts, m, pres, a, b, st, tl, maxit,
                                                        y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt, vc)
            evals += ev
            if level == 1 and ok and det > 0.0:
                ok, res, det, ev = _newton(v, alpha, beta, pts, m, pres, a, b, 1.0, steps, tol, maxit,
                                           y, Y, ws, Ws, cs, sn, r, J, LU, piv, dx, vt, rt, Jt)
                evals += ev
                if not (ok and det > 0.0):
                    continue  # polishing failed: leave it to the full-resolution level
            elif level == 1:
                continue
            rank = 0 if (ok and det > 0.0) else (1 if ok else 2)
            if rank < best_rank or (rank == best_rank and rank == 2 and res < best_res):
                best_rank = rank
                best_level = level
                best_res = res
                best_det = det
                for i in range(n):
                    best_v[i] = v[i]
            if best_rank == 0:
                break
        if best_rank == 0:
            break
    for i in range(n):
        v_out[i] = best_v[i]
    return (OK if best_rank <= 1 else NOT_CONVERGED), best_res, best_det, evals, best_level == 0


@nb.njit(cache=True)
def _final_pass(beta, alpha, L, Lc, kappa, kb, kt, steps, v, pos, rot, psi_tip, uz_tip,
                s_n, psi_n, uz_n, p_n, t_n):  # pragma: no cover - numba
    """Integrate twist + frame (p, R) from the converged v; tip pose, tip twist state, optional nodes.

    Node arrays (recorded when s_n has more than one entry): s_n (N,), psi_n/uz_n (N, n), p_n/t_n
    (N, 3) at every RK4 node, N = (2n + 1) steps + 1; unused trailing nodes repeat the tip. Returns the tip arc length.
    """
    n = beta.shape[0]
    nn = 2 * n
    ns = nn + 12  # [psi, u_z, p(3), R row-major(9)]
    pts = np.empty(2 * n + 2)
    m = _segments(beta, L, Lc, pts)
    pres = np.empty((2 * n + 1, n))
    a = np.empty((2 * n + 1, n))
    b = np.empty((2 * n + 1, n))
    _coeffs(pts, m, beta, L, Lc, kappa, kb, kt, pres, a, b)
    y = np.zeros(ns)
    ws = np.empty((5, ns))
    Yd = np.empty((0, nn))
    dYd = np.empty((0, nn))
    cs = np.empty(n)
    sn = np.empty(n)
    record = s_n.shape[0] > 1
    for i in range(n):
        y[i] = alpha[i] - beta[i] * v[i]
        y[n + i] = v[i]
    y[nn + 3] = 1.0
    y[nn + 7] = 1.0
    y[nn + 11] = 1.0
    node = 0
    if record:
        s_n[0] = 0.0
        for i in range(n):
            psi_n[0, i] = y[i]
            uz_n[0, i] = y[n + i]
        for c in range(3):
            p_n[0, c] = 0.0
            t_n[0, c] = y[nn + 3 + 3 * c + 2]
    for k in range(m - 1):
        ds = pts[k + 1] - pts[k]
        if ds <= 0.0:
            continue
        h = ds / steps
        for st in range(steps):
            for stage in range(4):
                if stage == 0:
                    src = y
                else:
                    src = ws[0]
                    f = 0.5 * h if stage < 3 else h
                    for i in range(ns):
                        ws[0, i] = y[i] + f * ws[stage, i]
                der = ws[stage + 1]
                X, Yv = _rhs(src, Yd, Yd.shape[0], n, k, pres, a, b, 1.0, cs, sn, der, dYd)
                ux = -Yv
                uy = X
                o = nn + 3
                # p' = R e3 ; R' = R [u]x with u = (ux, uy, 0): col0 = -uy c2, col1 = ux c2, col2 = uy c0 - ux c1
                for rr in range(3):
                    c0 = src[o + 3 * rr]
                    c1 = src[o + 3 * rr + 1]
                    c2 = src[o + 3 * rr + 2]
                    der[nn + rr] = c2
                    der[o + 3 * rr] = -uy * c2
                    der[o + 3 * rr + 1] = ux * c2
                    der[o + 3 * rr + 2] = uy * c0 - ux * c1
            h6 = h / 6.0
            for i in range(ns):
                y[i] += h6 * (ws[1, i] + 2.0 * ws[2, i] + 2.0 * ws[3, i] + ws[4, i])
            if record:
                node += 1
                s_n[node] = pts[k] + (st + 1) * h
                for i in range(n):
                    psi_n[node, i] = y[i]
                    uz_n[node, i] = y[n + i]
                for c in range(3):
                    p_n[node, c] = y[nn + c]
                    t_n[node, c] = y[nn + 3 + 3 * c + 2]
    if record:
        for j in range(node + 1, s_n.shape[0]):
            s_n[j] = s_n[node]
            for i in range(n):
                psi_n[j, i] = psi_n[node, i]
                uz_n[j, i] = uz_n[node, i]
            for c in range(3):
                p_n[j, c] = p_n[node, c]
                t_n[j, c] = t_n[node, c]
    for c in range(3):
        pos[c] = y[nn + c]
    # re-orthonormalise R (one polar-decomposition Newton step; RK4 drift is ~1e-9)
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = y[nn + 3 + 3 * i + j]
    RtR = R.T @ R
    Rn = 1.5 * R - 0.5 * (R @ RtR)
    for i in range(3):
        for j in range(3):
            rot[i, j] = Rn[i, j]
    for i in range(n):
        psi_tip[i] = y[i]
        uz_tip[i] = y[n + i]
    return pts[m - 1]


@nb.njit(cache=True)
def _solve_row(q, L, Lc, kappa, kb, kt, steps, coarse, tol, maxit, guess, use_guess, v, pos, rot, psi_tip,
               uz_tip, info):  # pragma: no cover - numba
    n = L.shape[0]
    beta = q[:n]
    alpha = q[n:]
    status, res, det, evals, kept = _solve_twist(beta, alpha, L, Lc, kappa, kb, kt, steps, coarse, tol, maxit,
                                                 guess, use_guess, v)
    e0 = np.empty(1)
    e1 = np.empty((1, 1))
    _final_pass(beta, alpha, L, Lc, kappa, kb, kt, steps, v, pos, rot, psi_tip, uz_tip,
                e0, e1, e1, e1, e1)
    res = 0.0
    for i in range(n):
        res = max(res, abs(uz_tip[i]))
    info[0] = status
    info[1] = res
    info[2] = det
    info[3] = evals
    info[4] = 1.0 if kept else 0.0


@nb.njit(cache=True, nogil=True)
def solve_serial(q, L, Lc, kappa, kb, kt, steps, coarse, tol, maxit, guess, use_guess, v, pos, rot, psi_tip,
                 uz_tip, info):  # pragma: no cover - numba
    """Solve every row of q (m, 2n); guess (m, n) used where use_guess; info (m, 5) status/res/det/evals/
    whether Newton from the guess gave the result (the branch was kept)."""
    for k in range(q.shape[0]):
        _solve_row(q[k], L, Lc, kappa, kb, kt, steps, coarse, tol, maxit, guess[k], use_guess, v[k], pos[k],
                   rot[k], psi_tip[k], uz_tip[k], info[k])


@nb.njit(cache=True, nogil=True)
def solve_serial_rows(q, L, Lc, kappa, kb, kt, steps, coarse, tol, maxit, guess, use_guess, v, pos, rot,
                      psi_tip, uz_tip, info):  # pragma: no cover - numba
    """As solve_serial with tube parameters per row: Lc, kappa, kb, kt (m, n) (plants of their own)."""
    for k in range(q.shape[0]):
        _solve_row(q[k], L, Lc[k], kappa[k], kb[k], kt[k], steps, coarse, tol, maxit, guess[k], use_guess, v[k],
                   pos[k], rot[k], psi_tip[k], uz_tip[k], info[k])


@nb.njit(cache=True)
def residuals(q, L, Lc, kappa, kb, kt, steps, v, r_out, J_out, det_out):  # pragma: no cover - numba
    """Shooting residual r (m, n), its Jacobian dr/dv (m, n, n) and det at given twists v (m, n)."""
    n = L.shape[0]
    nn = 2 * n
    pts = np.empty(2 * n + 2)
    pres = np.empty((2 * n + 1, n))
    a = np.empty((2 * n + 1, n))
    b = np.empty((2 * n + 1, n))
    y = np.empty(nn)
    Y = np.empty((n, nn))
    ws = np.empty((5, nn))
    Ws = np.empty((5, n, nn))
    cs = np.empty(n)
    sn = np.empty(n)
    LU = np.empty((n, n))
    for k in range(q.shape[0]):
        beta = q[k, :n]
        alpha = q[k, n:]
        m = _segments(beta, L, Lc, pts)
        _coeffs(pts, m, beta, L, Lc, kappa, kb, kt, pres, a, b)
        _residual(v[k], alpha, beta, pts, m, pres, a, b, 1.0, steps, y, Y, ws, Ws, cs, sn, r_out[k], J_out[k])
        det_out[k] = _det(J_out[k], LU)


@nb.njit(cache=True)
def profiles(q, L, Lc, kappa, kb, kt, steps, v, s_n, psi_n, uz_n, p_n, t_n, tips):  # pragma: no cover
    """Node states of converged solutions v (m, n): arc length, twist state, position, tangent."""
    n = L.shape[0]
    pos = np.empty(3)
    rot = np.empty((3, 3))
    pt = np.empty(n)
    ut = np.empty(n)
    for k in range(q.shape[0]):
        tips[k] = _final_pass(q[k, :n], q[k, n:], L, Lc, kappa, kb, kt, steps, v[k], pos, rot, pt, ut,
                              s_n[k], psi_n[k], uz_n[k], p_n[k], t_n[k])


@nb.njit(cache=True)
def hermite_backbone(s_n, p_n, t_n, tips, n_points, out):  # pragma: no cover - numba
    """n_points positions evenly spaced in arc length on [0, tip], cubic Hermite between RK4 nodes."""
    N = s_n.shape[1]
    for k in range(s_n.shape[0]):
        j0 = 0
        for j in range(n_points):
            s = tips[k] * j / (n_points - 1)
            while j0 < N - 2 and s_n[k, j0 + 1] < s:
                j0 += 1
            h = s_n[k, j0 + 1] - s_n[k, j0]
            if h <= 0.0:
                for c in range(3):
                    out[k, j, c] = p_n[k, j0 + 1, c] if s >= s_n[k, j0 + 1] else p_n[k, j0, c]
                continue
            t = (s - s_n[k, j0]) / h
            t = min(max(t, 0.0), 1.0)
            h00 = (1.0 + 2.0 * t) * (1.0 - t) ** 2
            h10 = t * (1.0 - t) ** 2
            h01 = t * t * (3.0 - 2.0 * t)
            h11 = t * t * (t - 1.0)
            for c in range(3):
                out[k, j, c] = (h00 * p_n[k, j0, c] + h10 * h * t_n[k, j0, c] + h01 * p_n[k, j0 + 1, c]
                                + h11 * h * t_n[k, j0 + 1, c])


# ---------------------------------------------------------------------------------------------
# Python model
# ---------------------------------------------------------------------------------------------

_PARALLEL_FROM = 32  # batch size from which the threaded kernel pays for its start-up
_WORKERS = min(os.cpu_count() or 1, 8)  # threads for large batches (os.cpu_count() costs 20 µs a call)
_POOL: ThreadPoolExecutor | None = None


def _pool(workers: int) -> ThreadPoolExecutor:
    """One long-lived pool for the batched solves (starting threads per call cost more than a solve)."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(workers, thread_name_prefix="cosserat")
    return _POOL
PARAM_KEYS = ("Lc", "kappa", "kb", "kt")  # per-configuration tube parameters Cosserat.solve accepts


@dataclass
class CosseratSolution:
    """Result of `Cosserat.solve` for a batch of configurations (leading shape `...` of q).

    position, rotation: tip position (..., 3) and backbone (zero-twist) frame (..., 3, 3) in ctr_base,
    the frame convention of the constant-curvature model. material_rotation: tube 1's material frame
    at the tip, rotation @ Rz(psi_tip[..., 0]). uz0: converged twists u_iz(0) at the port (..., n);
    psi0: tube angles psi_i(0) = alpha_i - beta_i u_iz(0) at the port; psi_tip / uz_tip: each tube's
    angle and twist at its own distal end (uz_tip is the shooting residual). converged: Newton met the
    tolerance; residual: max_i |u_iz(tip_i)| (1/m); stability: det(d r / d u_z(0)) =
    det(d psi(beta) / d psi(L)) (> 0 stable, < 0 unstable, 0 at a snap; 1 for straight tubes);
    evaluations: shooting integrations spent. followed: Newton from the initial guess gave the result
    (the guess's equilibrium branch was followed; False where solved cold or where that branch was
    lost, i.e. the robot snapped to another equilibrium). backbone: (..., n_points, 3) or None.
    """

    position: np.ndarray
    rotation: np.ndarray
    uz0: np.ndarray
    psi0: np.ndarray
    psi_tip: np.ndarray
    uz_tip: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    stability: np.ndarray
    evaluations: np.ndarray
    followed: np.ndarray
    backbone: np.ndarray | None = None

    @property
    def tip_pose(self) -> TipPose:
        return TipPose(self.position, self.rotation)

    @property
    def material_rotation(self) -> np.ndarray:
        """Tube 1's material frame at the tip (..., 3, 3): rotation @ Rz(psi_tip[..., 0]), on demand (a
        controller's many small solves never read it)."""
        c, s = np.cos(self.psi_tip[..., 0]), np.sin(self.psi_tip[..., 0])
        R = self.rotation
        return np.stack([c[..., None] * R[..., 0] + s[..., None] * R[..., 1],
                         c[..., None] * R[..., 1] - s[..., None] * R[..., 0], R[..., 2]], axis=-1)

    @property
    def stable(self) -> np.ndarray:
        """Converged and det > 0."""
        return self.converged & (self.stability > 0.0)


class Cosserat(KinematicModel):
    """Torsionally compliant, load-free Cosserat-rod model of an n-tube CTR (shooting + Newton, numba).

    steps: RK4 steps per segment between transition points (the integration restarts at each).
    coarse_steps: steps per segment of the cheap grid that cold solves search on before polishing.
    tol: Newton tolerance on max_i |u_iz(tip_i)| (1/m). max_iter: Newton iterations per attempt.
    warm_start: single-configuration calls start Newton from the last single-configuration solution
    when q moved by at most warm_radius (metres and radians, max-norm); batches always start every
    row from its `initial_guess` or cold, so a batch equals a loop of cold solves. Cold solves start
    from the torsionally rigid twist (u_z(0) = 0) and fall back to continuation in the torsional
    coupling from the rigid solution. The transmission (s < 0) is straight and load free, so its
    length -beta_i (from the robot's tube lengths) sets the torsional wind-up.
    """

    name = "cosserat"

    def __init__(self, robot: Robot, steps: int = 8, tol: float = 1e-9, max_iter: int = 30,
                 warm_start: bool = True, warm_radius: float = 0.2, coarse_steps: int = 3):
        super().__init__(robot)
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.steps = int(steps)
        self.coarse_steps = max(1, int(coarse_steps))
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self.warm_radius = float(warm_radius)
        self.threads: int | None = None  # solver threads of a large batch; None: one per core, at most 8
        self._L = robot.lengths.astype(np.float64)
        self._Lc = robot.curved_lengths.astype(np.float64)
        self._kappa = robot.precurvatures.astype(np.float64)
        self._kb = robot.bending_stiffnesses.astype(np.float64)
        self._kt = robot.torsional_stiffnesses.astype(np.float64)
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (q, u_z(0)) of the last single solve

    # -- core -------------------------------------------------------------------------------
    def _row_params(self, params: dict[str, np.ndarray] | None, m: int) -> tuple[np.ndarray, ...] | None:
        """Per-row tube parameters (Lc, kappa, kb, kt), each (m, n), from `params` (None: the robot's)."""
        if params is None:
            return None
        n = self.n_tubes
        unknown = set(params) - set(PARAM_KEYS)
        if unknown:
            raise ValueError(f"params: unknown keys {sorted(unknown)}; known: {PARAM_KEYS}")
        out = []
        for key, nominal in zip(PARAM_KEYS, (self._Lc, self._kappa, self._kb, self._kt), strict=True):
            a = np.asarray(params.get(key, nominal), dtype=np.float64)
            try:
                a = np.broadcast_to(a, (m, n))
            except ValueError:
                raise ValueError(f"params[{key!r}] must broadcast to ({m}, {n}), got shape {a.shape}") from None
            if not np.all(np.isfinite(a)) or np.any(a < 0) or (key in ("kb", "kt") and np.any(a <= 0)):
                raise ValueError(f"params[{key!r}] must be finite and positive")
            out.append(np.ascontiguousarray(a))
        return tuple(out)

    def _run(self, qf: np.ndarray, guess: np.ndarray | None,
             params: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, ...]:
        m, n = qf.shape[0], self.n_tubes
        use_guess = guess is not None
        g = np.ascontiguousarray(guess, dtype=np.float64) if use_guess else np.zeros((m, n))
        v = np.empty((m, n))
        pos = np.empty((m, 3))
        rot = np.empty((m, 3, 3))
        psi_tip = np.empty((m, n))
        uz_tip = np.empty((m, n))
        info = np.empty((m, 5))
        rows = self._row_params(params, m)
        tail = (self.steps, self.coarse_steps, self.tol, self.max_iter)

        def run(c: slice) -> None:
            if rows is None:
                solve_serial(qf[c], self._L, self._Lc, self._kappa, self._kb, self._kt, *tail, g[c], use_guess,
                             v[c], pos[c], rot[c], psi_tip[c], uz_tip[c], info[c])
            else:
                solve_serial_rows(qf[c], self._L, *(a[c] for a in rows), *tail, g[c], use_guess,
                                  v[c], pos[c], rot[c], psi_tip[c], uz_tip[c], info[c])

        workers = _WORKERS if self.threads is None else self.threads
        if m >= _PARALLEL_FROM and workers > 1:
            # rows are independent: contiguous chunks in threads (the kernel releases the GIL) give
            # exactly what one serial call gives
            bounds = np.linspace(0, m, 4 * workers + 1).astype(int)
            list(_pool(workers).map(run, [slice(lo, hi) for lo, hi in itertools.pairwise(bounds) if hi > lo]))
        else:
            run(slice(0, m))
        return v, pos, rot, psi_tip, uz_tip, info

    def _guess(self, qf: np.ndarray, initial_guess: np.ndarray | None) -> np.ndarray | None:
        m, n = qf.shape[0], self.n_tubes
        if initial_guess is not None:
            g = initial_guess
            if not (isinstance(g, np.ndarray) and g.dtype == np.float64 and g.shape == (m, n)
                    and g.flags.c_contiguous):  # the common case (a batch's own twists) needs no copy
                g = np.ascontiguousarray(np.broadcast_to(np.asarray(g, dtype=np.float64), (m, n)))
            if not np.isfinite(g).all():
                raise ValueError("initial_guess must be finite")
            return g
        if m == 1 and self.warm_start and self._last is not None:
            q_last, v_last = self._last
            if np.max(np.abs(qf[0] - q_last)) <= self.warm_radius:
                return v_last.reshape(1, n)
        return None

    def _remember(self, qf: np.ndarray, v: np.ndarray, info: np.ndarray) -> None:
        if qf.shape[0] == 1 and self.warm_start:
            if info[0, 0] == OK and info[0, 2] > 0.0:
                self._last = (qf[0].copy(), v[0].copy())
            else:
                self._last = None

    def _check_q(self, q: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
        qf, lead = self._flat(q)
        if not np.isfinite(qf).all():
            raise ValueError("q must be finite")
        return qf, lead

    # -- public API ---------------------------------------------------------------------------
    def solve(self, q: np.ndarray, initial_guess: np.ndarray | None = None,
              n_points: int | None = 50, params: dict[str, np.ndarray] | None = None) -> CosseratSolution:
        """Solve the boundary-value problem for q (..., 2n); initial_guess: u_z(0) (..., n) or None.

        With initial_guess None a single configuration is warm-started from the previous single
        solve (see the class docstring), a batch is solved cold row by row. params: tube parameters
        per configuration (keys PARAM_KEYS: Lc, kappa, kb, kt, each broadcastable to (m, n)), e.g.
        a batch of randomised plants; missing keys keep the robot's values. Calls with params are
        never warm-started from, nor remembered for, the single-call cache.
        """
        qf, lead = self._check_q(q)
        n = self.n_tubes
        guess = self._guess(qf, initial_guess) if params is None or initial_guess is not None else None
        v, pos, rot, psi_tip, uz_tip, info = self._run(qf, guess, params)
        if params is None:
            self._remember(qf, v, info)
        beta, alpha = qf[:, :n], qf[:, n:]
        bb = None
        if n_points is not None:
            bb = self._backbone_from(qf, v, n_points, self._row_params(params, qf.shape[0]))
            bb = bb.reshape((*lead, n_points, 3))
        vec = (*lead, n)
        return CosseratSolution(
            position=pos.reshape((*lead, 3)),
            rotation=rot.reshape((*lead, 3, 3)),
            uz0=v.reshape(vec),
            psi0=(alpha - beta * v).reshape(vec),
            psi_tip=psi_tip.reshape(vec),
            uz_tip=uz_tip.reshape(vec),
            converged=(info[:, 0] == OK).reshape(lead),
            residual=info[:, 1].reshape(lead),
            stability=info[:, 2].reshape(lead),
            evaluations=info[:, 3].astype(np.int64).reshape(lead),
            followed=(info[:, 4] > 0.5).reshape(lead),
            backbone=bb,
        )

    def tip_pose(self, q: np.ndarray) -> TipPose:
        qf, lead = self._check_q(q)
        v, pos, rot, _, _, info = self._run(qf, self._guess(qf, None))
        self._remember(qf, v, info)
        return TipPose(pos.reshape((*lead, 3)), rot.reshape((*lead, 3, 3)))

    def tip_position(self, q: np.ndarray) -> np.ndarray:
        return self.tip_pose(q).position

    def backbone(self, q: np.ndarray, n_points: int = 50) -> np.ndarray:
        return self.solve(q, n_points=n_points).backbone

    def _nodes(self, qf: np.ndarray, v: np.ndarray,
               rows: tuple[np.ndarray, ...] | None = None) -> tuple[np.ndarray, ...]:
        m, n = qf.shape[0], self.n_tubes
        N = (2 * n + 1) * self.steps + 1
        s_n = np.empty((m, N))
        psi_n = np.empty((m, N, n))
        uz_n = np.empty((m, N, n))
        p_n = np.empty((m, N, 3))
        t_n = np.empty((m, N, 3))
        tips = np.empty(m)
        v = np.ascontiguousarray(v)
        if rows is None:
            profiles(qf, self._L, self._Lc, self._kappa, self._kb, self._kt, self.steps, v,
                     s_n, psi_n, uz_n, p_n, t_n, tips)
        else:
            for k in range(m):  # a plant of its own per row
                c = slice(k, k + 1)
                profiles(qf[c], self._L, *(a[k] for a in rows), self.steps, v[c], s_n[c], psi_n[c], uz_n[c],
                         p_n[c], t_n[c], tips[c])
        return s_n, psi_n, uz_n, p_n, t_n, tips

    def _backbone_from(self, qf: np.ndarray, v: np.ndarray, n_points: int,
                       rows: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        if n_points < 2:
            raise ValueError(f"n_points must be >= 2, got {n_points}")
        s_n, _, _, p_n, t_n, tips = self._nodes(qf, v, rows)
        out = np.empty((qf.shape[0], n_points, 3))
        hermite_backbone(s_n, p_n, t_n, tips, n_points, out)
        return out

    def twist_profile(self, q: np.ndarray, initial_guess: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Converged twist state at every RK4 node: s (..., N), psi and u_z (..., N, n), NaN past a tube's tip."""
        qf, lead = self._check_q(q)
        n = self.n_tubes
        v = self.solve(qf, initial_guess=initial_guess, n_points=None).uz0.reshape(-1, n)
        s_n, psi_n, uz_n, _, _, _ = self._nodes(qf, v)
        tip = qf[:, :n] + self._L  # (m, n)
        absent = s_n[:, :, None] > tip[:, None, :] + 1e-12
        psi_n[absent] = np.nan
        uz_n[absent] = np.nan
        N = s_n.shape[1]
        return {"s": s_n.reshape((*lead, N)), "psi": psi_n.reshape((*lead, N, n)),
                "uz": uz_n.reshape((*lead, N, n))}

    def shooting_residual(self, q: np.ndarray, uz0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For candidate base twists uz0 (..., n): residual u_iz(tip_i) (..., n), d r / d uz0 (..., n, n), det.

        No solve: lets callers inspect any equilibrium (e.g. an unstable one the solver avoids).
        """
        qf, lead = self._check_q(q)
        n = self.n_tubes
        v = np.array(np.broadcast_to(np.asarray(uz0, dtype=np.float64), (*lead, n)).reshape(-1, n))
        m = qf.shape[0]
        r = np.empty((m, n))
        J = np.empty((m, n, n))
        det = np.empty(m)
        residuals(qf, self._L, self._Lc, self._kappa, self._kb, self._kt, self.steps, v, r, J, det)
        return r.reshape((*lead, n)), J.reshape((*lead, n, n)), det.reshape(lead)

    def jacobian(self, q: np.ndarray, h: float = 1e-6, orientation: bool = False) -> np.ndarray:
        """Tip Jacobian d p / d q (..., 3, 2n) by central differences of warm-started solves.

        With orientation=True, (..., 6, 2n): rows 3..5 are the angular velocity (in ctr_base) of the
        backbone tip frame per unit joint rate. Each perturbed solve starts from the solution at q,
        so it follows the same equilibrium branch; the RK4 grid moves smoothly with q (fixed steps per
        segment), so the differences are smooth too (except where two transition points cross).
        """
        qf, lead = self._check_q(q)
        m, nq = qf.shape
        n = self.n_tubes
        v0, _, R0, _, _, _ = self._run(qf, self._guess(qf, None))
        qp = np.repeat(qf[:, None, :], 2 * nq, axis=1)
        idx = np.arange(nq)
        qp[:, 2 * idx, idx] += h
        qp[:, 2 * idx + 1, idx] -= h
        guess = np.repeat(v0[:, None, :], 2 * nq, axis=1).reshape(-1, n)
        _, pos, rot, _, _, _ = self._run(np.ascontiguousarray(qp.reshape(-1, nq)), guess)
        pos = pos.reshape(m, nq, 2, 3)
        Jp = ((pos[:, :, 0] - pos[:, :, 1]) / (2 * h)).transpose(0, 2, 1)  # (m, 3, nq)
        if not orientation:
            return Jp.reshape((*lead, 3, nq))
        rot = rot.reshape(m, nq, 2, 3, 3)
        dR = (rot[:, :, 0] - rot[:, :, 1]) / (2 * h)  # (m, nq, 3, 3)
        W = dR @ np.swapaxes(R0, -1, -2)[:, None]  # skew: [omega]x
        omega = 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0],
                                W[..., 1, 0] - W[..., 0, 1]], axis=-1)  # (m, nq, 3)
        J = np.concatenate([Jp, omega.transpose(0, 2, 1)], axis=1)
        return J.reshape((*lead, 6, nq))
