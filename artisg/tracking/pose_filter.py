"""An adaptive error-state Kalman filter and RTS smoother for a pose track on SE(3) (constant velocity).

State (nominal): position p [m], orientation R (3x3), linear velocity v [m/s] and angular
velocity w [rad/s], all in the world frame. Error state, shape (12,): (dp, dtheta, dv, dw)
with R_true = Exp(dtheta) R (a world-frame, left perturbation). Orientation is never a
quaternion inside the filter, so q and -q are the same measurement and angles never wrap;
output quaternions are made sign-continuous.

Model per step dt (Singer-damped constant velocity):
    p <- p + b v,  R <- Exp(b w) R,  v <- a v,  w <- a w,  a = exp(-dt / tau), b = tau (1 - a)
with white-acceleration process noise. A measurement is a pose with its own 6x6 covariance
(from PnP: it grows with the reprojection error and shrinks with the number of corners), so
good detections pull hard and poor ones little; a measurement whose Mahalanobis distance to
the prediction exceeds the gate is rejected; frames without one are predicted only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.validation import check_number

# chi-square(6) quantile 1 - 1e-4: a correct measurement is rejected once in 10^4 frames.
GATE_CHI2_6DOF = 27.86
STATUS_MEASURED = "measured"
STATUS_REJECTED = "rejected"
STATUS_PREDICTED = "predicted"
STATUSES = (STATUS_MEASURED, STATUS_REJECTED, STATUS_PREDICTED)


@dataclass(frozen=True)
class PoseFilterParams:
    """Noise model and gating of PoseFilter.

    Attributes:
        accel_psd: white linear-acceleration spectral density [m^2/s^3].
        angular_accel_psd: white angular-acceleration spectral density [rad^2/s^3].
        velocity_tau_s: velocity correlation time [s]; velocities decay towards 0 while coasting.
        position_floor_m: std added to every measured position (camera SLAM noise, layout error) [m].
        rotation_floor_rad: std added to every measured orientation [rad].
        gate_chi2: Mahalanobis-squared threshold on the 6-D innovation.
        max_consecutive_rejects: after this many rejections in a row the filter restarts on the
            measurement (the track, not the measurements, was wrong).
        init_velocity_std: std of the initial linear velocity [m/s].
        init_angular_velocity_std: std of the initial angular velocity [rad/s].
    """

    accel_psd: float = 0.5
    angular_accel_psd: float = 5.0
    velocity_tau_s: float = 1.0
    position_floor_m: float = 0.0005
    rotation_floor_rad: float = np.deg2rad(0.1)
    gate_chi2: float = GATE_CHI2_6DOF
    max_consecutive_rejects: int = 8
    init_velocity_std: float = 0.5
    init_angular_velocity_std: float = 2.0

    def __post_init__(self):
        for name in ("accel_psd", "angular_accel_psd", "velocity_tau_s", "gate_chi2",
                     "init_velocity_std", "init_angular_velocity_std"):
            check_number("PoseFilterParams", name, float(getattr(self, name)), positive=True)
        for name in ("position_floor_m", "rotation_floor_rad"):
            check_number("PoseFilterParams", name, float(getattr(self, name)))
        if int(self.max_consecutive_rejects) < 1:
            raise InputError(f"max_consecutive_rejects must be >= 1, got {self.max_consecutive_rejects!r}")


# Below this rotation angle [rad] Exp and Log use their series forms.
_SMALL_ANGLE = 1e-8


def _exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (3,) [rad] (Rodrigues)."""
    th = float(np.sqrt(phi @ phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if th < _SMALL_ANGLE:
        return np.eye(3) + K
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / (th * th)) * (K @ K)


def _log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [rad] of a rotation matrix, angle in [0, pi]."""
    c = (np.trace(R) - 1.0) / 2.0
    if c > 0.999:  # small angle: near-exact series, avoids 0/0
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
        s = float(np.sqrt(w @ w))
        return w if s < _SMALL_ANGLE else w * (np.arcsin(min(s, 1.0)) / s)
    return Rotation.from_matrix(R).as_rotvec()  # robust near pi


@dataclass
class FilterState:
    """Nominal state and error covariance (12, 12) (dp, dtheta, dv, dw)."""

    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    w: np.ndarray
    P: np.ndarray

    def copy(self) -> "FilterState":
        return FilterState(self.p.copy(), self.R.copy(), self.v.copy(), self.w.copy(), self.P.copy())


class PoseFilter:
    """Forward error-state Kalman filter; one ``step`` per frame."""

    def __init__(self, params: PoseFilterParams | None = None):
        self.params = params or PoseFilterParams()
        self.state: FilterState | None = None
        self.consecutive_rejects = 0
        self.restarted = False  # set by the last update when it restarted the filter
        p = self.params
        self._floor = np.diag([p.position_floor_m ** 2] * 3 + [p.rotation_floor_rad ** 2] * 3)

    def transition(self, dt: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Error-state transition F (12, 12), process noise Q (12, 12), and (a, b) for step dt [s]."""
        tau = self.params.velocity_tau_s
        a = float(np.exp(-dt / tau))
        b = tau * (1.0 - a)
        F = np.eye(12)
        F[:6, 6:] = b * np.eye(6)
        F[6:, 6:] = a * np.eye(6)
        q = np.array([self.params.accel_psd] * 3 + [self.params.angular_accel_psd] * 3)
        Q = np.zeros((12, 12))
        Q[:6, :6] = np.diag(q * dt ** 3 / 3.0)
        Q[:6, 6:] = Q[6:, :6] = np.diag(q * dt ** 2 / 2.0)
        Q[6:, 6:] = np.diag(q * dt)
        return F, Q, a, b

    def initialise(self, T_world: np.ndarray, cov: np.ndarray) -> None:
        """Start the track at a measured pose T_world (4, 4) with covariance cov (6, 6)."""
        P = np.zeros((12, 12))
        P[:6, :6] = cov + self._floor
        P[6:9, 6:9] = np.eye(3) * self.params.init_velocity_std ** 2
        P[9:, 9:] = np.eye(3) * self.params.init_angular_velocity_std ** 2
        self.state = FilterState(T_world[:3, 3].copy(), T_world[:3, :3].copy(), np.zeros(3), np.zeros(3), P)
        self.consecutive_rejects = 0

    def predict(self, dt: float) -> None:
        """Propagate the state by dt [s] (dt >= 0)."""
        s = self.state
        F, Q, a, b = self.transition(dt)
        s.p = s.p + b * s.v
        s.R = _exp(b * s.w) @ s.R
        s.v = a * s.v
        s.w = a * s.w
        s.P = F @ s.P @ F.T + Q

    def innovation(self, T_world: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Innovation (6,) (dp, dtheta) of a measured pose and its covariance S (6, 6)."""
        s = self.state
        nu = np.concatenate([T_world[:3, 3] - s.p, _log(T_world[:3, :3] @ s.R.T)])
        return nu, s.P[:6, :6] + cov + self._floor

    def update(self, T_world: np.ndarray, cov: np.ndarray) -> tuple[str, float]:
        """Fuse a measured pose T_world (4, 4) with covariance cov (6, 6) of (dp, dtheta).

        Returns (status, d2): "measured" if fused, "rejected" if its squared Mahalanobis
        distance d2 passed the gate (the state is then unchanged, unless this was the
        ``max_consecutive_rejects``-th rejection in a row: the filter restarts on it and
        returns "measured").
        """
        self.restarted = False
        nu, S = self.innovation(T_world, cov)
        S_inv = np.linalg.inv(S)
        d2 = float(nu @ S_inv @ nu)
        if d2 > self.params.gate_chi2:
            self.consecutive_rejects += 1
            if self.consecutive_rejects >= self.params.max_consecutive_rejects:
                self.initialise(T_world, cov)
                self.restarted = True
                return STATUS_MEASURED, d2
            return STATUS_REJECTED, d2
        s = self.state
        K = s.P[:, :6] @ S_inv
        dx = K @ nu
        s.p = s.p + dx[:3]
        s.R = _exp(dx[3:6]) @ s.R
        s.v = s.v + dx[6:9]
        s.w = s.w + dx[9:]
        IKH = np.eye(12)
        IKH[:, :6] -= K
        s.P = IKH @ s.P @ IKH.T + K @ (cov + self._floor) @ K.T
        self.consecutive_rejects = 0
        return STATUS_MEASURED, d2


@dataclass(frozen=True)
class FilteredTrack:
    """The output of filter_poses.

    Attributes:
        T_world: filtered (or smoothed) poses, shape (N, 4, 4).
        status: per frame "measured", "rejected" or "predicted", shape (N,).
        mahalanobis2: squared Mahalanobis distance of each frame's measurement to the
            prediction, NaN where there was none, shape (N,).
        restarts: frames where the filter (re)started, shape (R,).
        position_std: std of the estimated position, sqrt(trace/3) [m], shape (N,).
    """

    T_world: np.ndarray
    status: np.ndarray
    mahalanobis2: np.ndarray
    restarts: np.ndarray
    position_std: np.ndarray

    def quaternions_xyzw(self) -> np.ndarray:
        """Orientations (N, 4) [qx, qy, qz, qw], sign-continuous (q_k . q_k-1 >= 0)."""
        return continuous_quaternions(Rotation.from_matrix(self.T_world[:, :3, :3]).as_quat())


def continuous_quaternions(q_xyzw: np.ndarray) -> np.ndarray:
    """Flip quaternions (N, 4) so that consecutive ones have a non-negative dot product."""
    q = np.array(q_xyzw, dtype=float)
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return q


def poses_from_xyzw(poses: np.ndarray) -> np.ndarray:
    """4x4 transforms (N, 4, 4) from rows (N, 7) [x, y, z, qx, qy, qz, qw]; NaN rows stay NaN."""
    poses = np.asarray(poses, dtype=float)
    T = np.full((len(poses), 4, 4), np.nan)
    ok = np.all(np.isfinite(poses), axis=1)
    T[ok] = np.eye(4)
    if ok.any():
        T[ok, :3, :3] = Rotation.from_quat(poses[ok, 3:]).as_matrix()
        T[ok, :3, 3] = poses[ok, :3]
    return T


def filter_poses(t: np.ndarray, T_meas: np.ndarray, cov_meas: np.ndarray, *,
                 params: PoseFilterParams | None = None, smooth: bool = True) -> FilteredTrack:
    """Filter a measured pose track; frames whose measurement is NaN are predicted only.

    Args:
        t: timestamps [s], shape (N,), strictly increasing.
        T_meas: measured poses T_world_x, shape (N, 4, 4); all-NaN where a frame has none.
        cov_meas: covariances (N, 6, 6) of the world-frame left perturbation (dp [m], dtheta [rad]).
        params: noise model and gate.
        smooth: also run the Rauch-Tung-Striebel backward pass (offline use).

    Frames before the first accepted measurement take its pose ("predicted"); with `smooth`, so do
    frames after the last one (a hand is more likely to have stopped than to go on at its last
    velocity; their position std still grows). Raises
    InputError on bad shapes or when no frame has a measurement.
    """
    t = np.asarray(t, dtype=float)
    T_meas = np.asarray(T_meas, dtype=float)
    cov_meas = np.asarray(cov_meas, dtype=float)
    n = len(t)
    if t.ndim != 1 or T_meas.shape != (n, 4, 4) or cov_meas.shape != (n, 6, 6):
        raise InputError(f"expected t (N,), T_meas (N, 4, 4), cov_meas (N, 6, 6); got {t.shape}, "
                         f"{T_meas.shape}, {cov_meas.shape}")
    if n and np.any(np.diff(t) <= 0):
        raise InputError("timestamps must be strictly increasing")
    has = np.all(np.isfinite(T_meas.reshape(n, -1)), axis=1) & np.all(np.isfinite(cov_meas.reshape(n, -1)), axis=1)
    if not has.any():
        raise InputError("no frame has a pose measurement: nothing to track")
    kf = PoseFilter(params)
    status = np.full(n, STATUS_PREDICTED, dtype=object)
    d2 = np.full(n, np.nan)
    first = int(np.argmax(has))
    filt: list[FilterState | None] = [None] * n
    pred: list[FilterState | None] = [None] * n  # predicted state at k (from k-1)
    restarts = [first]
    kf.initialise(T_meas[first], cov_meas[first])
    status[first] = STATUS_MEASURED
    filt[first] = kf.state.copy()
    for k in range(first + 1, n):
        kf.predict(t[k] - t[k - 1])
        pred[k] = kf.state.copy()
        if has[k]:
            status[k], d2[k] = kf.update(T_meas[k], cov_meas[k])
            if kf.restarted:
                restarts.append(k)
        filt[k] = kf.state.copy()
    states = filt
    if smooth:
        states = _rts(kf, t, filt, pred, first, set(restarts))
    out = np.tile(np.eye(4), (n, 1, 1))
    pos_std = np.full(n, np.nan)
    for k in range(first, n):
        out[k, :3, :3], out[k, :3, 3] = states[k].R, states[k].p
        pos_std[k] = np.sqrt(np.trace(states[k].P[:3, :3]) / 3.0)
    out[:first] = out[first]
    pos_std[:first] = pos_std[first]
    if smooth:  # offline: after the last accepted measurement hold its pose rather than extrapolate a velocity
        last = int(np.flatnonzero(status == STATUS_MEASURED)[-1])
        out[last + 1:] = out[last]
    return FilteredTrack(out, status.astype(str), d2, np.array(restarts, dtype=int), pos_std)


def _rts(kf: PoseFilter, t, filt, pred, first: int, restarts: set[int]) -> list:
    """Rauch-Tung-Striebel backward pass on the error state; restarts cut the track into segments."""
    n = len(t)
    smooth = list(filt)
    for k in range(n - 2, first - 1, -1):
        if (k + 1) in restarts:
            continue  # k+1 was re-initialised: it carries no information about k
        f, p, s_next = filt[k], pred[k + 1], smooth[k + 1]
        F, _, _, _ = kf.transition(t[k + 1] - t[k])
        G = f.P @ F.T @ np.linalg.inv(p.P)
        dx = np.concatenate([s_next.p - p.p, _log(s_next.R @ p.R.T), s_next.v - p.v, s_next.w - p.w])
        c = G @ dx
        smooth[k] = FilterState(f.p + c[:3], _exp(c[3:6]) @ f.R, f.v + c[6:9], f.w + c[9:],
                                f.P + G @ (s_next.P - p.P) @ G.T)
    return smooth
