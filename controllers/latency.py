"""Command latency compensation: where the base will be when the command sent now acts.

A command sent at time t reaches the wheels at t + L. Between now and then the base moves on
the commands already in flight, so feedback computed from the pose measured now corrects an
error the base no longer has, and under a long enough L the loop oscillates (a Smith predictor's
problem). ``CommandHistory`` keeps the commands of the last L seconds and integrates them from
the measured pose: the tracker then closes its loop on the predicted pose, the pose its command
will meet. Feedback still corrects what the prediction gets wrong (slip, a weaker motor), one
latency later.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from controllers.limits import finite


def integrate_twist(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """``pose`` (x, y, yaw) after driving (v, omega) for ``dt``: the exact arc, midpoint form."""
    x, y, yaw = pose
    mid = yaw + 0.5 * omega * dt
    if abs(omega * dt) > 1e-9:  # the chord of the arc: 2 sin(omega dt / 2) / omega
        chord = 2.0 * np.sin(0.5 * omega * dt) / omega
    else:
        chord = dt
    return np.array([x + v * chord * np.cos(mid), y + v * chord * np.sin(mid), yaw + omega * dt])


class CommandHistory:
    """The commands sent in the last ``latency`` seconds, and the pose they lead to."""

    def __init__(self, latency: float):
        self.latency = finite("latency", latency)
        if self.latency < 0:
            raise ValueError(f"latency must be a non-negative number of seconds, got {latency!r}")
        self._sent: deque[tuple[float, float, float]] = deque()

    def reset(self) -> None:
        self._sent.clear()

    def record(self, stamp: float, v: float, omega: float) -> None:
        self._sent.append((float(stamp), float(v), float(omega)))
        # the oldest one kept is the command acting now, issued at or before stamp - latency
        while len(self._sent) > 1 and self._sent[1][0] <= stamp - self.latency + 1e-9:
            self._sent.popleft()

    def predict(self, pose: np.ndarray, stamp: float) -> np.ndarray:
        """The pose at ``stamp + latency`` from ``pose`` at ``stamp``, driven by the commands
        in flight: over [stamp, stamp + latency] each acts ``latency`` after it was sent."""
        pose = np.asarray(pose, float)
        if self.latency == 0.0 or not self._sent:
            return pose.copy()
        end = stamp + self.latency
        sent = list(self._sent)
        for i, (issued, v, omega) in enumerate(sent):
            start = max(issued + self.latency, stamp)
            stop = min(sent[i + 1][0] + self.latency if i + 1 < len(sent) else end, end)
            if stop > start:
                pose = integrate_twist(pose, v, omega, stop - start)
        return pose
