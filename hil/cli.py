"""The ``stepnav hil`` subcommands' parser; their handlers live in hil/commands.py, imported
only when one runs."""

from __future__ import annotations

import argparse
import sys

from stepnav.arguments import PLAN_WEIGHT_HELP


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``stepnav hil``: its subcommands, each handled in hil/commands.py."""
    def run_hil(args: argparse.Namespace) -> int:
        from hil import commands

        try:
            name = {"eval": "evaluate"}.get(args.hil_command, args.hil_command.replace("-", "_"))
            return getattr(commands, name)(args)
        except (TimeoutError, ConnectionError, RuntimeError) as exc:  # the vehicle, not the arguments
            print(f"stepnav hil {args.hil_command}: {exc}", file=sys.stderr)
            return 1

    p = sub.add_parser("hil", help="hardware in the loop: MAVLink bridge, simulated vehicle, checks")
    hil = p.add_subparsers(dest="hil_command", required=True, metavar="HIL_COMMAND")

    def link_args(q: argparse.ArgumentParser, camera: bool = True) -> None:
        q.add_argument("--connect", required=True,
                       help="pymavlink connection string, e.g. udpout:127.0.0.1:14550 or /dev/ttyTHS0,921600")
        q.add_argument("--key", default=None, help="MAVLink 2 signing key file (32 bytes or 64 hex digits, mode 600)")
        q.add_argument("--require-signing", action="store_true", help="refuse to run without signing")
        q.add_argument("--unsigned", action="store_true",
                       help="run without a key on a link that leaves this machine (refused by default)")
        q.add_argument("--system-id", type=int, default=255, help="our system id (default: 255, a GCS)")
        q.add_argument("--target-system", type=int, default=1, help="the vehicle's system id (default: 1)")
        q.add_argument("--verbose", action="store_true")
        if camera:
            q.add_argument("--camera", default=None,
                           help="OpenCV VideoCapture source: device index, file, HTTP/RTSP URL or GStreamer pipeline")
            q.add_argument("--depth", default=None, metavar="URL",
                           help="depth stream aligned to --camera (16-bit PNG parts in mm, as "
                                "sim-vehicle --depth serves at /depth), for methods that read depth")
            q.add_argument("--width", type=int, default=96, help="policy input width (default: 96)")
            q.add_argument("--height", type=int, default=96, help="policy input height (default: 96)")

    q = hil.add_parser("sim-vehicle", help="serve the simulator as an ArduPilot-Rover-like MAVLink vehicle")
    q.add_argument("--listen", default="udpin:127.0.0.1:14550",
                   help="udpin:HOST:PORT to serve MAVLink on; port 0 picks a free one (default: %(default)s)")
    q.add_argument("--camera-port", type=int, default=8554,
                   help="MJPEG-over-HTTP camera port on the same host; 0 picks a free one, -1 none (default: 8554)")
    q.add_argument("--camera-hz", type=float, default=None, help="camera rate (default: the simulator's, 4 Hz)")
    q.add_argument("--camera-quality", type=int, default=90,
                   help="JPEG quality of the MJPEG stream (1-100; default: 90); /lossless serves "
                        "the same frames as PNG")
    q.add_argument("--key", default=None, help="signing key file: with it, unsigned packets are rejected")
    q.add_argument("--unsigned", action="store_true",
                   help="listen without a key on an address other than loopback (refused by default)")
    q.add_argument("--depth", action="store_true",
                   help="render the camera's depth too and serve it at /depth beside the frames")
    q.add_argument("--world", choices=("default", "flat"), default="default",
                   help="robots/jackal/scene.xml or an empty 30 m arena, when no --scene (default: default)")
    q.add_argument("--scene", choices=("indoor", "urban"), default=None,
                   help="serve a procedural scene instead, with its moving agents, from its start pose")
    q.add_argument("--seed", type=int, default=0, help="scene seed (default: 0)")
    q.add_argument("--randomization", default="basic", help="scene randomisation (default: basic)")
    q.add_argument("--pose", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
                   help="start pose, ENU metres and radians (default: the scene's start, else the origin)")
    q.add_argument("--system-id", type=int, default=1)
    q.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="an ArduPilot Rover parameter at start, repeatable: SYSID_MYGCS (the only "
                        "system obeyed, 255), FS_GCS_ENABLE (0: GCS failsafe off, as ArduPilot "
                        "ships), FS_GCS_TIMEOUT (5 s), FS_ACTION (2 Hold, or 0), SPEED_MAX "
                        "(m/s), ATC_STR_RAT_MAX (deg/s); a ground station sets them too (PARAM_SET)")
    q.add_argument("--origin", default=None, metavar="LAT,LON,ALT",
                   help="where the odometry frame's origin lies, for GLOBAL_POSITION_INT and "
                        "HOME_POSITION (default: ArduPilot SITL's home, -35.363261,149.165230,584)")
    q.add_argument("--setpoint-timeout", type=float, default=3.0,
                   help="stop without setpoints, s (default: 3.0, ArduPilot Rover's GUIDED timeout)")
    q.add_argument("--no-odometry", action="store_true",
                   help="send no ODOMETRY, as an autopilot without it; the bridge then reads "
                        "LOCAL_POSITION_NED and ATTITUDE")
    q.add_argument("--odometry-hz", type=float, default=50.0, help="ODOMETRY rate (default: 50)")
    q.add_argument("--start-on-arm", action="store_true",
                   help="hold the simulation still (no physics, walkers waiting, the camera's "
                        "first view) until first armed in GUIDED: an episode starts at its time 0")
    q.add_argument("--verbose", action="store_true")

    q = hil.add_parser("run", help="drive any MAVLink base with the navigator")
    link_args(q)
    q.add_argument("--method", default="stepnav", help="registered method (default: stepnav)")
    q.add_argument("--checkpoint", default=None,
                   help="policy checkpoint (default: CHECKPOINTS/<method>-sim.pt)")
    q.add_argument("--checkpoints", default="checkpoints", help="checkpoint folder (default: checkpoints)")
    q.add_argument("--steps", type=int, default=None, help="refinement steps (default: the method's)")
    q.add_argument("--device", default="auto", help="auto, cpu or cuda[:N] (default: auto)")
    q.add_argument("--runtime", choices=("torch", "onnx"), default="torch",
                   help="where StepNav's networks run: PyTorch or onnxruntime on the CPU "
                        "(stepnav.runtime; default: torch)")
    q.add_argument("--goal", action="append", default=None, metavar="X,Y",
                   help="goal in metres; in the start frame (x forward, y left) unless --goal-frame odom "
                        "(default: 5,0). Repeat it for a route of subgoals, the last the goal: "
                        "each no farther from the one before than the policy's trained goal "
                        "range (8 m)")
    q.add_argument("--goal-frame", choices=("start", "odom"), default="start",
                   help="start: relative to the robot's pose at start; odom: the odometry frame, ENU")
    q.add_argument("--max-plans", type=int, default=500,
                   help="give up after this many plans, 4 a second (default: 500, the paper's budget)")
    q.add_argument("--plan-weight", type=float, default=None, help=PLAN_WEIGHT_HELP)
    q.add_argument("--command-latency", type=float, default=None, metavar="SECONDS",
                   help="command latency the tracker compensates (default: half the link's "
                        "median TIMESYNC round trip, measured at the start; the base's own "
                        "actuation delay adds to it)")
    q.add_argument("--out", default=None, help="write the run's summary here as JSON")
    q.add_argument("--arm", action="store_true", help="switch to GUIDED and arm (never done without it)")

    q = hil.add_parser("eval", help="stepnav eval's episodes over MAVLink, each against its own "
                                    "simulated vehicle, with the same records and report")
    q.add_argument("--methods", default="expert,stepnav", help="(default: expert,stepnav)")
    q.add_argument("--tasks", default="basic", help="(default: basic)")
    q.add_argument("--kinds", default="indoor,urban", help="(default: indoor,urban)")
    q.add_argument("--episodes", type=int, default=10, help="seeds per cell (default: 10)")
    q.add_argument("--split", default="test", help="test or val (default: test)")
    q.add_argument("--groups", type=int, default=3, help="disjoint seed groups (default: 3)")
    q.add_argument("--steps", default="5", help="refinement steps, as stepnav eval's: e.g. 5,10 "
                   "or 'published', each method's paper's count (default: 5)")
    q.add_argument("--plan-weight", type=float, default=None, help=PLAN_WEIGHT_HELP)
    q.add_argument("--camera-jpeg", type=int, default=None, metavar="QUALITY",
                   help="read the vehicle's MJPEG stream at this JPEG quality, as from a real "
                        "camera (default: its /lossless PNG stream, the frames as rendered, as in "
                        "process; compare with stepnav eval --camera-jpeg QUALITY)")
    q.add_argument("--latency", choices=("fixed", "measured"), default="fixed",
                   help="when a plan takes effect: as in process, the method's fixed latency after "
                        "its view (or when ready, if later), or when ready, as on the robot "
                        "(default: fixed)")
    q.add_argument("--max-plans", type=int, default=None,
                   help="planning steps per episode (default: as stepnav eval, the paper's 500 or "
                        "three times a longer route's drive, sim.pipelines.evaluate.plan_budget)")
    q.add_argument("--checkpoints", default="checkpoints", help="(default: checkpoints)")
    q.add_argument("--device", default="cpu", help="auto, cpu or cuda (default: cpu)")
    q.add_argument("--threads", type=int, default=1, help="torch threads of a learned policy (default: 1)")
    q.add_argument("--against", default=None, metavar="FOLDER",
                   help="a stepnav eval folder: comparison-<its name>.md puts its outcomes beside these")
    q.add_argument("--out", default="results/hil", help="(default: results/hil)")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.add_argument("--verbose", action="store_true")

    q = hil.add_parser("check", help="pre-field-trial validation suite; writes report.json and "
                                     "report.md; exits 0 PASS, 1 FAIL, 3 INCOMPLETE (a check skipped)")
    link_args(q)
    q.add_argument("--out", default="runs/hil-check", help="report folder (default: runs/hil-check)")
    q.add_argument("--yes", action="store_true", help="run the motion checks without asking")
    q.add_argument("--speed", type=float, default=0.3, help="motion test speed, m/s (default: 0.3)")
    q.add_argument("--distance", type=float, default=1.0, help="motion test bound, m (default: 1.0)")

    q = hil.add_parser("stop", help="e-stop: zero velocity and a forced disarm sent straight to the vehicle")
    link_args(q, camera=False)
    q.add_argument("--retries", type=int, default=10)

    q = hil.add_parser("keygen", help="write a fresh 32-byte signing key (mode 600)")
    q.add_argument("--out", required=True, help="key file, outside the repository")
    q.add_argument("--force", action="store_true", help="replace an existing file")
    p.set_defaults(handler=run_hil)
