"""Unicycle tracking laws: Kanayama's for a moving reference, a point law for the last few cm."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.limits import clamp, positive


def wrap(angle: float) -> float:
    """``angle`` in [-pi, pi)."""
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


@dataclass(frozen=True)
class TrackingGains:
    """Gains of Kanayama's law (Kanayama et al., ICRA 1990) and of the final approach.

    Linearised about the reference, Kanayama's lateral error obeys
    e_y'' + v_r k_theta e_y' + v_r^2 k_y e_y = 0: the loop is a spring in *distance*, natural
    wavelength 2 pi / sqrt(k_y) and damping k_theta / (2 sqrt(k_y)), the same at every speed.
    k_y = 6 /m^2 settles a lateral offset within about 1.5 m of travel; k_theta = 2 sqrt(k_y)
    would be critical damping, a little less (0.9) answers faster and overshoots by under 1%.
    ``max_correction`` bounds the along-track speed correction k_x e_x, so a robot held back
    (by a bump, or by wheel slip) catches up gently instead of at full speed. ``steer_accel``
    bounds the yaw-rate correction likewise: after a kick of 0.3 rad at 1 m/s the unbounded law
    asks for more yaw acceleration than the command smoother passes (3 rad/s^2), lags it, and
    winds up into a weave of +-0.4 rad that grows instead of decaying. The loop swings at
    v sqrt(k_y) rad/s, so a correction bounded by steer_accel / (v sqrt(k_y)) (1 rad/s at
    1 m/s, 2 rad/s at 0.5 m/s) stays out of that saturation and settles, and a slow robot
    still turns hard onto a path it faces away from.

    The lateral and heading terms are scaled by max(v_r, ``min_gain_speed``) rather than v_r:
    starting from rest misaligned with the path, or at the end of a plan, v_r is near zero and
    pure Kanayama would let the heading error stand while the robot creeps sideways off the path.

    The final approach caps its yaw rate at ``approach_yaw_rate`` (slowing its speed by the
    same factor): a skid-steer base turning in place scrubs its origin sideways by a centimetre
    or so per radian, and stopping a fast turn on the goal spends that much of the tolerance.
    The same cap holds when the robot turns in place to face a plan that starts behind it.
    """

    k_x: float = 1.5  # 1/s, along-track
    k_y: float = 6.0  # 1/m^2, lateral
    k_theta: float = 4.4  # 1/m, heading
    max_correction: float = 0.3  # m/s
    steer_accel: float = 2.4  # rad/s^2: the yaw acceleration a correction may ask for
    min_gain_speed: float = 0.25  # m/s
    k_rho: float = 2.0  # 1/s, final approach: speed per metre to the goal
    k_alpha: float = 2.5  # 1/s, final approach: yaw rate per radian of bearing to the goal
    approach_yaw_rate: float = 0.8  # rad/s

    def __post_init__(self) -> None:
        if not self.k_alpha > self.k_rho:
            raise ValueError(f"k_alpha ({self.k_alpha}) must exceed k_rho ({self.k_rho}) "
                             "for the final approach to converge")
        for name in ("k_x", "k_y", "k_theta", "max_correction", "steer_accel", "min_gain_speed", "k_rho",
                     "k_alpha", "approach_yaw_rate"):
            positive(name, getattr(self, name))


@dataclass(frozen=True)
class TrackingError:
    """Reference minus robot, in the robot frame: along-track, lateral (left), heading."""

    x: float
    y: float
    heading: float


def tracking_error(pose: np.ndarray, ref_x: float, ref_y: float, ref_heading: float) -> TrackingError:
    dx, dy = ref_x - pose[0], ref_y - pose[1]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return TrackingError(c * dx + s * dy, -s * dx + c * dy, wrap(ref_heading - pose[2]))


def kanayama(error: TrackingError, v_ref: float, omega_ref: float,
             gains: TrackingGains) -> tuple[float, float]:
    """(v, omega) that drive ``error`` to zero while following (v_ref, omega_ref)."""
    correction = float(clamp(gains.k_x * error.x, -gains.max_correction, gains.max_correction))
    v = v_ref * np.cos(error.heading) + correction
    gain_speed = max(abs(v_ref), gains.min_gain_speed)
    steer = gain_speed * (gains.k_y * error.y + gains.k_theta * np.sin(error.heading))
    # The loop swings at v sqrt(k_y) rad/s: a correction of amplitude c asks for c v sqrt(k_y)
    # of yaw acceleration, held within steer_accel.
    cap = gains.steer_accel / (gain_speed * np.sqrt(gains.k_y))
    omega = omega_ref + float(clamp(steer, -cap, cap))
    return float(v), float(omega)


class GoalApproach:
    """Drive to a point and stop there, forwards or backwards, whichever is nearer in heading.

    v = k_rho rho cos(alpha), omega = k_alpha alpha with alpha the bearing of the goal from the
    robot's nose (or tail when backing up): rho falls monotonically as long as |alpha| < 90
    degrees. The driving direction changes only when the goal is more than 120 degrees off the
    current one, so that a goal almost abeam does not make the law flip between the two.

    Within ``near`` of the goal the law no longer steers and only closes the distance along
    the current heading: a skid-steer base turning in place does not turn about its origin
    (the simulated Jackal's origin circles at about 6 cm), so a few centimetres from the goal
    every correction of the bearing moves the goal abeam again and the robot spins. Outside
    ``near`` the bearing law has already pointed the robot at the goal, so what is left abeam
    is small. It has arrived within ``tolerance`` of the goal, or when nothing is left to close
    along the heading.
    """

    SWITCH = np.radians(120.0)

    def __init__(self, gains: TrackingGains, tolerance: float, near: float, forward: bool = True):
        self.gains = gains
        self.tolerance = positive("tolerance", tolerance)
        self.near = positive("near", near)
        self.forward = forward
        self.arrived = False

    def __call__(self, pose: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
        dx, dy = goal[0] - pose[0], goal[1] - pose[1]
        c, s = np.cos(pose[2]), np.sin(pose[2])
        along = c * dx + s * dy
        rho = float(np.hypot(dx, dy))
        if rho < self.tolerance:
            self.arrived = True
            return 0.0, 0.0
        if rho < self.near:
            if abs(along) < 0.1 * self.tolerance:
                self.arrived = True
                return 0.0, 0.0
            return float(self.gains.k_rho * along), 0.0
        bearing = wrap(np.arctan2(dy, dx) - pose[2])
        alpha = bearing if self.forward else wrap(bearing - np.pi)
        if abs(alpha) > self.SWITCH:
            self.forward = not self.forward
            alpha = wrap(alpha - np.pi)
        sign = 1.0 if self.forward else -1.0
        v = sign * self.gains.k_rho * rho * max(np.cos(alpha), 0.0)
        omega = self.gains.k_alpha * alpha
        # Capping omega alone would let the robot orbit the goal; scaling both keeps the
        # curvature of the uncapped law, which converges whenever k_alpha > k_rho.
        scale = min(1.0, self.gains.approach_yaw_rate / max(abs(omega), 1e-12))
        return float(v * scale), float(omega * scale)
