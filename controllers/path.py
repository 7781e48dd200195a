"""A smooth planar path through waypoints: arc length, heading, curvature and projection."""

from __future__ import annotations

import numpy as np

from controllers.limits import positive


def _second_derivatives(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot second derivatives of the not-a-knot cubic spline through (t, y), y of shape (n+1, d).

    Not-a-knot rather than natural end conditions: a natural spline forces zero curvature at the
    first waypoint, which is exactly where the robot is, and would cut the feedforward yaw rate
    there on every replan.
    """
    n = len(t) - 1
    h = np.diff(t)
    m = np.zeros((n + 1, n + 1))
    rhs = np.zeros((n + 1, y.shape[1]))
    if n == 1:
        m[0, 0] = m[1, 1] = 1.0  # a straight segment
        return np.zeros_like(y)
    slope = np.diff(y, axis=0) / h[:, None]
    for i in range(1, n):
        m[i, i - 1:i + 2] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        rhs[i] = 6.0 * (slope[i] - slope[i - 1])
    if n == 2:  # three points: not-a-knot is the parabola through them
        m[0, :2] = 1.0, -1.0
        m[2, 1:] = 1.0, -1.0
    else:
        m[0, :3] = -h[1], h[0] + h[1], -h[0]
        m[n, n - 2:] = -h[n - 1], h[n - 1] + h[n - 2], -h[n - 2]
    return np.linalg.solve(m, rhs)


class Path:
    """A path sampled densely along arc length ``s`` (from 0 at the first waypoint).

    Beyond either end the path continues straight along its end tangent, so a robot that starts
    a little behind the first waypoint or runs past the last one still has a defined reference.
    """

    def __init__(self, s: np.ndarray, xy: np.ndarray, heading: np.ndarray, curvature: np.ndarray):
        self.s, self.xy, self.heading, self.curvature = s, xy, heading, curvature
        self._curvature_rate: np.ndarray | None = None

    @classmethod
    def through(cls, points: np.ndarray, resolution: float = 0.02, lead_in: float = 0.0) -> "Path":
        """The not-a-knot cubic spline through ``points`` (K x 2, K >= 2, consecutive distinct).

        ``lead_in`` continues the first cubic backwards by that much arc length (at most one
        waypoint spacing), and the path starts there: a plan's first waypoint is one spacing
        ahead of the robot, and a reference on a straight tangent behind it would lose the
        curvature, and with it the feedforward yaw rate, right where the robot is.
        """
        resolution = positive("resolution", resolution)
        lead_in = float(lead_in)
        if not np.isfinite(lead_in) or lead_in < 0:
            raise ValueError(f"lead_in must be a non-negative number of metres, got {lead_in!r}")
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
            raise ValueError(f"points must be an array of shape (K, 2) with K >= 2, got shape {points.shape}")
        chord = np.linalg.norm(np.diff(points, axis=0), axis=1)
        if not np.all(chord > 0):
            raise ValueError("points must not repeat consecutively")
        t = np.concatenate([[0.0], np.cumsum(chord)])
        mm = _second_derivatives(t, points)
        counts = np.maximum(1, np.ceil(chord / resolution).astype(int))
        seg = np.repeat(np.arange(len(chord)), counts)
        frac = np.concatenate([np.arange(c) / c for c in counts])
        seg = np.append(seg, len(chord) - 1)
        frac = np.append(frac, 1.0)
        back = min(lead_in, chord[0])
        if back > 0:
            n = int(np.ceil(back / resolution))
            seg = np.concatenate([np.zeros(n, dtype=int), seg])
            frac = np.concatenate([-back / chord[0] * np.arange(n, 0, -1) / n, frac])
        w = chord[seg][:, None]
        u = frac[:, None] * w
        m0, m1 = mm[seg], mm[seg + 1]
        y0, y1 = points[seg], points[seg + 1]
        xy = (m0 * (w - u) ** 3 + m1 * u ** 3) / (6 * w) + (y0 / w - m0 * w / 6) * (w - u) \
            + (y1 / w - m1 * w / 6) * u
        d1 = (-m0 * (w - u) ** 2 + m1 * u ** 2) / (2 * w) + (y1 - y0) / w - (m1 - m0) * w / 6
        d2 = (m0 * (w - u) + m1 * u) / w
        speed = np.linalg.norm(d1, axis=1)
        heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
        curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed ** 3
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        return cls(s, xy, heading, curvature)

    @property
    def curvature_rate(self) -> np.ndarray:
        """d(curvature)/ds at the samples, for the feedforward yaw acceleration."""
        if self._curvature_rate is None:
            self._curvature_rate = np.gradient(self.curvature, self.s) if len(self.s) > 2 \
                else np.zeros_like(self.s)
        return self._curvature_rate

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def end(self) -> np.ndarray:
        return self.xy[-1]

    def curvature_rate_at(self, s: float) -> float:
        if s <= 0.0 or s >= self.length:
            return 0.0
        return float(np.interp(s, self.s, self.curvature_rate))

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, heading, curvature) at arc length ``s``; straight extrapolation beyond the ends."""
        s = float(s)
        if s <= 0.0:
            return self._extrapolate(0, s)
        if s >= self.length:
            return self._extrapolate(-1, s - self.length)
        i = int(np.searchsorted(self.s, s, side="right")) - 1
        f = (s - self.s[i]) / (self.s[i + 1] - self.s[i])
        x, y = self.xy[i] + f * (self.xy[i + 1] - self.xy[i])
        heading = self.heading[i] + f * (self.heading[i + 1] - self.heading[i])
        kappa = self.curvature[i] + f * (self.curvature[i + 1] - self.curvature[i])
        return float(x), float(y), float(heading), float(kappa)

    def _extrapolate(self, index: int, ds: float) -> tuple[float, float, float, float]:
        h = float(self.heading[index])
        x, y = self.xy[index] + ds * np.array([np.cos(h), np.sin(h)])
        return float(x), float(y), h, 0.0

    def project(self, point: np.ndarray, heading: float | None = None) -> tuple[float, float]:
        """(s, lateral offset, positive to the left) of the nearest point to ``point``.

        With ``heading`` given, only stretches of path pointing within 90 degrees of it are
        candidates, so that on a path that crosses itself the projection does not jump to the
        other branch.
        """
        q = np.asarray(point, dtype=float)[:2]
        a, d = self.xy[:-1], np.diff(self.xy, axis=0)
        ll = np.einsum("ij,ij->i", d, d)
        t = np.einsum("ij,ij->i", q - a, d) / ll
        t[1:] = np.maximum(t[1:], 0.0)
        t[:-1] = np.minimum(t[:-1], 1.0)
        foot = a + t[:, None] * d
        dist = np.linalg.norm(q - foot, axis=1)
        if heading is not None:
            seg_heading = np.arctan2(d[:, 1], d[:, 0])
            aligned = np.cos(seg_heading - heading) > 0.0
            if aligned.any():
                dist = np.where(aligned, dist, np.inf)
        i = int(np.argmin(dist))
        s = float(self.s[i] + t[i] * np.sqrt(ll[i]))
        r = q - foot[i]
        lateral = float((d[i, 0] * r[1] - d[i, 1] * r[0]) / np.sqrt(ll[i]))
        return s, lateral
