"""Batched linear Kalman filter over the state [x, y, vx, vy] of B tracks at once (numpy).

Shapes: x (B, 4) [m, m, m/s, m/s]; P (B, 4, 4); dt (B,) [s]; z (B, m); R (B, m, m); H (m, 4) or
(B, m, 4). Every track has its own dt, measurement and R, so one call advances a whole frame.

Model: constant velocity (CV), F = [[I, dt I], [0, I]], with piecewise-constant white-noise
acceleration of variance q = sigma_a^2 (Bar-Shalom, Li & Kirubarajan 2001, sec. 6.3.3)::

    Q = q * [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]

This is the Q of ``filterpy.common.Q_discrete_white_noise(dim=2, ...)`` per axis.

Update: the Joseph form (numerically safe for any gain, keeps P symmetric positive definite;
the same form ``filterpy.kalman.KalmanFilter.update`` uses)::

    y = z - H x;  S = H P H^T + R;  K = P H^T S^-1
    x <- x + K y; P <- (I - K H) P (I - K H)^T + K R K^T

Measurement models: position only (H = [I 0], m = 2) and position + velocity (H = I, m = 4).
A constant-acceleration or CTRV second model was not added: see README ("Motion model").
"""
from __future__ import annotations

import numpy as np

#: Position-only measurement matrix (2, 4).
H_POSITION = np.array([[1.0, 0.0, 0.0, 0.0],
                       [0.0, 1.0, 0.0, 0.0]])
#: Position + velocity measurement matrix (4, 4).
H_POSITION_VELOCITY = np.eye(4)
_I4 = np.eye(4)


def cv_transition(dt) -> np.ndarray:
    """F (B, 4, 4) of the CV model for per-track dt (B,) [s]."""
    dt = np.asarray(dt, dtype=np.float64).reshape(-1)
    F = np.broadcast_to(_I4, (dt.shape[0], 4, 4)).copy()
    F[:, 0, 2] = dt
    F[:, 1, 3] = dt
    return F


def cv_process_noise(dt, accel_std) -> np.ndarray:
    """Q (B, 4, 4) of the piecewise white-noise acceleration model; accel_std scalar or (B,)."""
    dt = np.asarray(dt, dtype=np.float64).reshape(-1)
    q = np.broadcast_to(np.asarray(accel_std, dtype=np.float64) ** 2, dt.shape)
    a = 0.25 * dt ** 4 * q                      # position variance
    b = 0.5 * dt ** 3 * q                       # position/velocity covariance
    c = dt ** 2 * q                             # velocity variance
    Q = np.zeros((dt.shape[0], 4, 4))
    Q[:, 0, 0] = Q[:, 1, 1] = a
    Q[:, 0, 2] = Q[:, 2, 0] = Q[:, 1, 3] = Q[:, 3, 1] = b
    Q[:, 2, 2] = Q[:, 3, 3] = c
    return Q


def predict(x, P, F, Q):
    """Generic linear predict: x <- F x, P <- F P F^T + Q (F, Q (B, n, n) or (n, n))."""
    x = np.einsum('...ij,...j->...i', F, x)
    P = F @ P @ np.swapaxes(F, -1, -2) + Q
    return x, P


def predict_cv(x, P, dt, accel_std):
    """CV predict with per-track dt (B,) [s] (or one scalar dt for all), in 2x2 blocks.

    With P = [[A, B], [B^T, C]]:  A' = A + dt (B + B^T) + dt^2 C,  B' = B + dt C,  C' = C; then + Q.
    A scalar dt uses the constant F and Q (x <- F x, P <- F P F^T + Q, 3 batched products; a
    broadcast P, one matrix for all rows, is propagated once and returned broadcast).
    """
    if np.ndim(dt) == 0:
        F = cv_transition([dt])[0]
        Q = cv_process_noise([dt], accel_std)[0]
        if _shared(P):                                   # one covariance for all rows
            return x @ F.T, np.broadcast_to(F @ P[0] @ F.T + Q, P.shape)
        return x @ F.T, F @ P @ F.T + Q
    dt = np.asarray(dt, dtype=np.float64).reshape(-1)
    d = dt[:, None, None]
    x = x.copy()
    x[:, :2] += dt[:, None] * x[:, 2:]
    A, B, C = P[:, :2, :2], P[:, :2, 2:], P[:, 2:, 2:]
    Pn = np.empty_like(P)
    Bn = B + d * C
    Pn[:, :2, :2] = A + d * (B + np.swapaxes(B, 1, 2)) + d * d * C
    Pn[:, :2, 2:] = Bn
    Pn[:, 2:, :2] = np.swapaxes(Bn, 1, 2)
    Pn[:, 2:, 2:] = C
    Pn += cv_process_noise(dt, accel_std)
    return x, Pn


def _shared(a) -> bool:
    """True when all rows of a (B, ...) array are one broadcast row (stride 0, B > 0)."""
    return a.ndim == 3 and a.shape[0] > 0 and a.strides[0] == 0


def update(x, P, z, R, H=None):
    """Joseph-form update of every track; returns new (x, P).

    H (m, 4) or (B, m, 4); ``None`` means the identity (position + velocity measured, m = 4),
    which skips the products with H. When P and R are broadcast arrays (one matrix for all
    rows, stride 0) the gain is computed once and the returned P is broadcast too.
    """
    if H is None and _shared(P) and _shared(R):
        # Every row has the same P and R (broadcast arrays, as built from configured noise):
        # one gain for all. Same arithmetic as below, on a single 4x4.
        P0, R0 = P[0], R[0]
        K = np.linalg.solve(P0 + R0, P0).T
        I_KH = _I4 - K
        P1 = I_KH @ P0 @ I_KH.T + K @ R0 @ K.T
        return x + (z - x) @ K.T, np.broadcast_to(P1, P.shape)
    if H is None:
        y = z - x                                                   # (B, 4) innovation
        S = P + R                                                   # (B, 4, 4)
        K = np.swapaxes(np.linalg.solve(S, P), -1, -2)              # P S^-1 (P, S symmetric)
        I_KH = _I4 - K
    else:
        H = np.asarray(H, dtype=np.float64)
        Ht = np.swapaxes(H, -1, -2)
        y = z - np.einsum('...ij,...j->...i', H, x)                 # (B, m) innovation
        PHt = P @ Ht                                                # (B, 4, m)
        S = H @ PHt + R                                             # (B, m, m)
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)  # P H^T S^-1
        I_KH = _I4 - K @ H                                          # (B, 4, 4)
    x = x + np.einsum('bij,bj->bi', K, y)
    Kt = np.swapaxes(K, -1, -2)
    P = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ R @ Kt
    return x, P


def update_position(x, P, z, R):
    """Position-only update: z (B, 2) [m], R (B, 2, 2) [m^2]."""
    return update(x, P, z, R, H_POSITION)


def update_position_velocity(x, P, z, R):
    """Position + velocity update: z (B, 4), R (B, 4, 4)."""
    return update(x, P, z, R, None)


def update_masked(x, P, z, R, H, mask):
    """:func:`update` applied only to the rows where ``mask`` (B,) is True (others unchanged)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return x, P
    x, P = x.copy(), P.copy()
    Hm = H if H is None or np.ndim(H) == 2 else H[idx]
    x[idx], P[idx] = update(x[idx], P[idx], z[idx], R[idx], Hm)
    return x, P


def measurement_noise(position_std, velocity_std, n: int, with_velocity: bool = True) -> np.ndarray:
    """Diagonal R (n, 4, 4) (or (n, 2, 2) without velocity) from per-axis standard deviations."""
    diag = [position_std ** 2] * 2 + ([velocity_std ** 2] * 2 if with_velocity else [])
    return np.broadcast_to(np.diag(diag), (n, len(diag), len(diag))).copy()
