"""A scripted drive through robots/jackal/scene.xml: camera frames as PNG and a rerun recording.

The path is open-loop (a timed sequence of twists), so it exercises the model, the camera and
the recording without any planner.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from sim.base import SimBase
from stepnav import atomic

# (duration s, v m/s, omega rad/s): past the landmarks, a left arc, a turn in place, back.
SCRIPT = ((4.0, 0.8, 0.0), (3.0, 0.6, 0.6), (2.0, 0.0, 1.2), (3.0, 0.8, 0.0))


def twist_at(t: float) -> tuple[float, float]:
    for duration, v, omega in SCRIPT:
        if t < duration:
            return v, omega
        t -= duration
    return 0.0, 0.0


def run_demo(out: Path, seconds: float = 12.0, rerun_path: str | Path | None = None) -> dict:
    import rerun as rr

    if not np.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"seconds must be a positive number, got {seconds!r}")
    out = Path(out)
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    recording_path = Path(rerun_path) if rerun_path else out / "demo.rrd"

    base = SimBase()
    obs = base.reset()
    rec = rr.RecordingStream("stepnav_demo")
    with atomic.atomic_path(recording_path) as tmp_rrd:
        rec.save(tmp_rrd)
        last_stamp, frames = -1.0, 0
        path = [obs.pose[:2].copy()]
        while base.time < seconds - 1e-9:
            base.command(*twist_at(base.time))
            base.step()
            obs = base.observe()
            path.append(obs.pose[:2].copy())
            rec.set_time("sim_time", duration=obs.stamp)
            rec.log("world/robot", rr.Transform3D(
                translation=[obs.pose[0], obs.pose[1], 0.0],
                rotation=rr.RotationAxisAngle(axis=[0, 0, 1], radians=obs.pose[2])))
            rec.log("robot/velocity/v", rr.Scalars(obs.velocity[0]))
            rec.log("robot/velocity/omega", rr.Scalars(obs.velocity[1]))
            if obs.image_stamp != last_stamp:
                last_stamp = obs.image_stamp
                rec.log("robot/camera/front", rr.Image(obs.image))
                ok, png = cv2.imencode(".png", cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR))
                if not ok:
                    raise RuntimeError("PNG encoding failed")
                atomic.write_bytes(frames_dir / f"{frames:04d}.png", png.tobytes())
                frames += 1
        rec.log("world/path", rr.LineStrips3D([np.c_[np.array(path), np.zeros(len(path))]]))
        rec.flush()
        rec.disconnect()
    base.close()
    summary = {
        "frames": frames,
        "frames_dir": str(frames_dir),
        "recording": str(recording_path),
        "sim_seconds": round(base.time, 4),
        "distance_m": float(np.linalg.norm(np.diff(np.array(path), axis=0), axis=1).sum()),
        "final_pose": [float(v) for v in obs.pose],
        "collided": bool(obs.collided),
    }
    atomic.write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary
