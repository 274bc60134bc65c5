"""Interacting multiple model estimator (Bar-Shalom; paper §1, §4) for the position of each hypothesis.

State per hypothesis h and model j: position x_hj (2,) [m, frame map] with covariance P_hj (2, 2), and
mode probability mu_hj. The models share the motion (the odometry displacement rotated into the map
frame) and differ in how much they trust it: process noise std ``sigma_floor_m + sigma_per_m * dist``
per update. One IMM cycle:

1. mixing: c_j = sum_i p_ij mu_i, mu_i|j = p_ij mu_i / c_j, x0_j = sum_i mu_i|j x_i,
   P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)^T);
2. model-conditioned filters: predict x_j = x0_j + u, P_j = P0_j + Q_j; update with the position z
   that the histogram match gave (measurement model H = I, noise R);
3. mode probabilities: mu_j = Lambda_j c_j / sum_k Lambda_k c_k, with Lambda_j = N(z; x_j, P_j + R);
4. combination: x = sum_j mu_j x_j, P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T).

All arrays carry the hypotheses in the first axis, so one call updates every hypothesis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from histloc_cli.jit import njit


@dataclass
class ImmState:
    """x float64 (H, M, 2), P float64 (H, M, 2, 2), mu float64 (H, M)."""

    x: np.ndarray
    P: np.ndarray
    mu: np.ndarray
    # combined() of this state, computed once: a state is never changed in place (every step returns a
    # new one), and callers only read the combined arrays
    _combined: tuple[np.ndarray, np.ndarray] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @classmethod
    def new(cls, xy: np.ndarray, *, sigma_m: float, n_models: int) -> ImmState:
        """Hypotheses at xy (H, 2) with isotropic std sigma_m and equal mode probabilities."""
        h = xy.shape[0]
        x = np.repeat(xy[:, None, :], n_models, axis=1).astype(np.float64)
        P = np.zeros((h, n_models, 2, 2))
        P[:, :, 0, 0] = P[:, :, 1, 1] = sigma_m**2
        mu = np.full((h, n_models), 1.0 / n_models)
        return cls(x, P, mu)

    @classmethod
    def with_combination(
        cls, x: np.ndarray, P: np.ndarray, mu: np.ndarray, xc: np.ndarray, Pc: np.ndarray
    ) -> ImmState:
        """A state whose combination (step 4: xc (H, 2), Pc (H, 2, 2)) a kernel already computed."""
        state = cls(x, P, mu)
        state._combined = (xc, Pc)
        return state

    def select(self, keep: np.ndarray) -> ImmState:
        return ImmState(self.x[keep].copy(), self.P[keep].copy(), self.mu[keep].copy())

    @staticmethod
    def concat(a: ImmState, b: ImmState) -> ImmState:
        return ImmState(np.concatenate([a.x, b.x]), np.concatenate([a.P, b.P]), np.concatenate([a.mu, b.mu]))

    def combined(self) -> tuple[np.ndarray, np.ndarray]:
        """Step 4: combined estimate (H, 2) and covariance (H, 2, 2) (do not modify them: they are cached)."""
        if self._combined is None:
            self._combined = combine(self.x, self.P, self.mu)
        return self._combined


def transition_matrix(n_models: int, p_stay: float) -> np.ndarray:
    """Markov switching matrix p_ij (float64 (M, M)): stay with p_stay, switch uniformly otherwise."""
    if n_models == 1:
        return np.ones((1, 1))
    p = np.full((n_models, n_models), (1.0 - p_stay) / (n_models - 1))
    np.fill_diagonal(p, p_stay)
    return p


@njit
def _mix(
    x: np.ndarray,
    P: np.ndarray,
    mu: np.ndarray,
    trans: np.ndarray,
    x0: np.ndarray,
    P0: np.ndarray,
    c: np.ndarray,
) -> None:
    """Step 1 for every hypothesis: c_j = sum_i p_ij mu_i (floored at 1e-300), mu_i|j = p_ij mu_i / c_j,
    x0_j = sum_i mu_i|j x_i, P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)^T).

    x (H, M, 2), P (H, M, 2, 2), mu (H, M), trans (M, M); fills x0, P0, c of the same shapes.
    """
    n_h, n_m = mu.shape
    for h in range(n_h):
        for j in range(n_m):
            cj = 0.0
            for i in range(n_m):
                cj += mu[h, i] * trans[i, j]
            cj = max(cj, 1e-300)
            c[h, j] = cj
            ax = 0.0
            ay = 0.0
            for i in range(n_m):
                w = mu[h, i] * trans[i, j] / cj
                ax += w * x[h, i, 0]
                ay += w * x[h, i, 1]
            x0[h, j, 0] = ax
            x0[h, j, 1] = ay
            p00 = 0.0
            p01 = 0.0
            p10 = 0.0
            p11 = 0.0
            for i in range(n_m):
                w = mu[h, i] * trans[i, j] / cj
                dx = x[h, i, 0] - ax
                dy = x[h, i, 1] - ay
                p00 += w * (P[h, i, 0, 0] + dx * dx)
                p01 += w * (P[h, i, 0, 1] + dx * dy)
                p10 += w * (P[h, i, 1, 0] + dy * dx)
                p11 += w * (P[h, i, 1, 1] + dy * dy)
            P0[h, j, 0, 0] = p00
            P0[h, j, 0, 1] = p01
            P0[h, j, 1, 0] = p10
            P0[h, j, 1, 1] = p11


def mix(state: ImmState, trans: np.ndarray) -> tuple[ImmState, np.ndarray]:
    """Step 1: mixed initial conditions per model, and the predicted mode probabilities c (H, M)."""
    h, m = state.mu.shape
    if trans.shape != (m, m) or state.x.shape != (h, m, 2) or state.P.shape != (h, m, 2, 2):
        raise ValueError(f"IMM shapes do not agree: mu {state.mu.shape}, trans {trans.shape}")
    x0 = np.empty((h, m, 2))
    P0 = np.empty((h, m, 2, 2))
    c = np.empty((h, m))
    _mix(
        np.ascontiguousarray(state.x, dtype=np.float64),
        np.ascontiguousarray(state.P, dtype=np.float64),
        np.ascontiguousarray(state.mu, dtype=np.float64),
        np.ascontiguousarray(trans, dtype=np.float64),
        x0,
        P0,
        c,
    )
    return ImmState(x0, P0, state.mu.copy()), c


def predict(state: ImmState, displacement_m: np.ndarray, q_sigma_m: np.ndarray) -> ImmState:
    """Step 2a: every model moves by the odometry displacement (2,) and adds noise std q_sigma_m (M,)."""
    x = state.x + displacement_m[None, None, :]
    P = state.P.copy()
    q = q_sigma_m**2
    P[:, :, 0, 0] += q[None, :]
    P[:, :, 1, 1] += q[None, :]
    return ImmState(x, P, state.mu)


@njit
def _mix_predict(
    x: np.ndarray,
    P: np.ndarray,
    mu: np.ndarray,
    trans: np.ndarray,
    u: np.ndarray,
    q_sigma_m: np.ndarray,
    x_out: np.ndarray,
    P_out: np.ndarray,
    c: np.ndarray,
    xc: np.ndarray,
    Pc: np.ndarray,
) -> None:
    """Steps 1 and 2a in one call (:func:`mix`, then :func:`predict`), and step 4 of the prediction with
    the previous mode probabilities mu (what ``predict(...).combined()`` gives): fills x_out (H, M, 2),
    P_out (H, M, 2, 2), c (H, M), xc (H, 2), Pc (H, 2, 2)."""
    _mix(x, P, mu, trans, x_out, P_out, c)
    n_h, n_m = mu.shape
    for h in range(n_h):
        for j in range(n_m):
            x_out[h, j, 0] = x_out[h, j, 0] + u[0]
            x_out[h, j, 1] = x_out[h, j, 1] + u[1]
            q = q_sigma_m[j] * q_sigma_m[j]
            P_out[h, j, 0, 0] += q
            P_out[h, j, 1, 1] += q
    _combine(x_out, P_out, mu, xc, Pc)


def mix_predict(
    state: ImmState, trans: np.ndarray, displacement_m: np.ndarray, q_sigma_m: np.ndarray
) -> tuple[ImmState, np.ndarray]:
    """``predict(mix(state, trans)[0], displacement_m, q_sigma_m)`` and c, in one compiled call; the
    returned state's combined() is already filled in."""
    h, m = state.mu.shape
    if trans.shape != (m, m) or state.x.shape != (h, m, 2) or state.P.shape != (h, m, 2, 2):
        raise ValueError(f"IMM shapes do not agree: mu {state.mu.shape}, trans {trans.shape}")
    if q_sigma_m.shape != (m,) or displacement_m.shape != (2,):
        raise ValueError(
            f"IMM prediction needs u (2,) and q (M,), got {displacement_m.shape}, {q_sigma_m.shape}"
        )
    x = np.empty((h, m, 2))
    P = np.empty((h, m, 2, 2))
    c = np.empty((h, m))
    xc = np.empty((h, 2))
    Pc = np.empty((h, 2, 2))
    _mix_predict(
        np.ascontiguousarray(state.x, dtype=np.float64),
        np.ascontiguousarray(state.P, dtype=np.float64),
        np.ascontiguousarray(state.mu, dtype=np.float64),
        np.ascontiguousarray(trans, dtype=np.float64),
        np.ascontiguousarray(displacement_m, dtype=np.float64),
        np.ascontiguousarray(q_sigma_m, dtype=np.float64),
        x,
        P,
        c,
        xc,
        Pc,
    )
    return ImmState.with_combination(x, P, state.mu.copy(), xc, Pc), c


@njit
def _update(
    x: np.ndarray,
    P: np.ndarray,
    c: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    valid: np.ndarray,
    x_out: np.ndarray,
    P_out: np.ndarray,
    mu_out: np.ndarray,
) -> None:
    """Steps 2b-3 for every hypothesis (H = I): S = P + R, K = P S^-1, x' = x + K nu, P' = (I - K) P
    (symmetrized), Lambda_j = N(nu; 0, S_j), mu_j = Lambda_j c_j / sum_k Lambda_k c_k (in logs, the
    largest term subtracted). Where valid[h] is False: x, P kept, mu = c.

    x (H, M, 2), P (H, M, 2, 2), c (H, M), z (H, 2), R (H, 2, 2), valid bool (H,); fills the outputs.
    """
    n_h, n_m = c.shape
    log_w = np.empty(n_m)
    for h in range(n_h):
        if not valid[h]:
            for j in range(n_m):
                x_out[h, j, 0] = x[h, j, 0]
                x_out[h, j, 1] = x[h, j, 1]
                for a in range(2):
                    for b in range(2):
                        P_out[h, j, a, b] = P[h, j, a, b]
                mu_out[h, j] = c[h, j]
            continue
        top = -np.inf
        for j in range(n_m):
            p00 = P[h, j, 0, 0]
            p01 = P[h, j, 0, 1]
            p10 = P[h, j, 1, 0]
            p11 = P[h, j, 1, 1]
            s00 = p00 + R[h, 0, 0]
            s01 = p01 + R[h, 0, 1]
            s10 = p10 + R[h, 1, 0]
            s11 = p11 + R[h, 1, 1]
            det = s00 * s11 - s01 * s10
            i00 = s11 / det
            i01 = -s01 / det
            i10 = -s10 / det
            i11 = s00 / det
            k00 = p00 * i00 + p01 * i10
            k01 = p00 * i01 + p01 * i11
            k10 = p10 * i00 + p11 * i10
            k11 = p10 * i01 + p11 * i11
            nx = z[h, 0] - x[h, j, 0]
            ny = z[h, 1] - x[h, j, 1]
            x_out[h, j, 0] = x[h, j, 0] + k00 * nx + k01 * ny
            x_out[h, j, 1] = x[h, j, 1] + k10 * nx + k11 * ny
            q00 = (1.0 - k00) * p00 - k01 * p10
            q01 = (1.0 - k00) * p01 - k01 * p11
            q10 = -k10 * p00 + (1.0 - k11) * p10
            q11 = -k10 * p01 + (1.0 - k11) * p11
            P_out[h, j, 0, 0] = q00
            P_out[h, j, 0, 1] = 0.5 * (q01 + q10)
            P_out[h, j, 1, 0] = 0.5 * (q01 + q10)
            P_out[h, j, 1, 1] = q11
            d2 = nx * (i00 * nx + i01 * ny) + ny * (i10 * nx + i11 * ny)
            lw = -0.5 * d2 - 0.5 * math.log(max(det, 1e-300)) - math.log(2.0 * math.pi) + math.log(c[h, j])
            log_w[j] = lw
            top = max(top, lw)
        tot = 0.0
        for j in range(n_m):
            log_w[j] = math.exp(log_w[j] - top)
            tot += log_w[j]
        for j in range(n_m):
            mu_out[h, j] = log_w[j] / tot


def update(state: ImmState, c: np.ndarray, z: np.ndarray, R: np.ndarray, valid: np.ndarray) -> ImmState:
    """Steps 2b-3: Kalman update with position z (H, 2), noise R (H, 2, 2), where valid (H,) is True.

    Hypotheses without a valid measurement keep their prediction and take mu = c.
    """
    h, m = c.shape
    if z.shape != (h, 2) or R.shape != (h, 2, 2) or valid.shape != (h,) or state.x.shape != (h, m, 2):
        raise ValueError(f"IMM update shapes do not agree: x {state.x.shape}, z {z.shape}, R {R.shape}")
    x_out = np.empty((h, m, 2))
    P_out = np.empty((h, m, 2, 2))
    mu_out = np.empty((h, m))
    _update(
        np.ascontiguousarray(state.x, dtype=np.float64),
        np.ascontiguousarray(state.P, dtype=np.float64),
        np.ascontiguousarray(c, dtype=np.float64),
        np.ascontiguousarray(z, dtype=np.float64),
        np.ascontiguousarray(R, dtype=np.float64),
        np.ascontiguousarray(valid, dtype=np.bool_),
        x_out,
        P_out,
        mu_out,
    )
    return ImmState(x_out, P_out, mu_out)


@njit
def _combine(x: np.ndarray, P: np.ndarray, mu: np.ndarray, xc: np.ndarray, Pc: np.ndarray) -> None:
    """Step 4: xc_h = sum_j mu_hj x_hj, Pc_h = sum_j mu_hj (P_hj + (x_hj - xc_h)(x_hj - xc_h)^T).

    x (H, M, 2), P (H, M, 2, 2), mu (H, M); fills xc (H, 2), Pc (H, 2, 2).
    """
    n_h, n_m = mu.shape
    for h in range(n_h):
        ax = 0.0
        ay = 0.0
        for j in range(n_m):
            ax += mu[h, j] * x[h, j, 0]
            ay += mu[h, j] * x[h, j, 1]
        xc[h, 0] = ax
        xc[h, 1] = ay
        p00 = 0.0
        p01 = 0.0
        p10 = 0.0
        p11 = 0.0
        for j in range(n_m):
            dx = x[h, j, 0] - ax
            dy = x[h, j, 1] - ay
            w = mu[h, j]
            p00 += w * (P[h, j, 0, 0] + dx * dx)
            p01 += w * (P[h, j, 0, 1] + dx * dy)
            p10 += w * (P[h, j, 1, 0] + dy * dx)
            p11 += w * (P[h, j, 1, 1] + dy * dy)
        Pc[h, 0, 0] = p00
        Pc[h, 0, 1] = p01
        Pc[h, 1, 0] = p10
        Pc[h, 1, 1] = p11


def combine(x: np.ndarray, P: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step 4: x (H, 2), P (H, 2, 2) from the model-conditioned x (H, M, 2), P (H, M, 2, 2), mu (H, M)."""
    h, m = mu.shape
    if x.shape != (h, m, 2) or P.shape != (h, m, 2, 2):
        raise ValueError(f"IMM combine shapes do not agree: x {x.shape}, P {P.shape}, mu {mu.shape}")
    xc = np.empty((h, 2))
    Pc = np.empty((h, 2, 2))
    _combine(
        np.ascontiguousarray(x, dtype=np.float64),
        np.ascontiguousarray(P, dtype=np.float64),
        np.ascontiguousarray(mu, dtype=np.float64),
        xc,
        Pc,
    )
    return xc, Pc
