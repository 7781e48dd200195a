"""The simulated vehicle's parameters: the ArduPilot Rover names that decide how it obeys and
when it stops, with ArduPilot's defaults, served over the MAVLink parameter protocol
(PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET, answered with PARAM_VALUE) so that a
ground station's ``param fetch`` and ``param set`` work on the rehearsal as on the real base.

Defaults are ArduPilot Rover's (Rover/Parameters.cpp), not the Jackal's or ours, so that a
rehearsal does not promise a faster stop than the real base gives: the GCS failsafe is off
until FS_GCS_ENABLE is set. The speed and turn-rate limits default to the Jackal's drive.
Imports nothing heavy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# MAV_PARAM_TYPE values (common.xml): what PARAM_VALUE says each parameter is
INT8, INT16, REAL32 = 2, 4, 9
ID_BYTES = 16  # a parameter id is at most 16 characters on the wire


@dataclass(frozen=True)
class Param:
    name: str
    default: float
    low: float
    high: float
    kind: int = REAL32
    values: tuple[float, ...] | None = None  # the accepted values, where only some are
    doc: str = ""

    def check(self, value) -> float:
        """``value`` as this parameter takes it, else ValueError saying what it takes."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if self.kind != REAL32 and math.isfinite(v) and v != round(v):
            raise ValueError(f"{self.name} must be an integer, got {value!r}")
        if not (math.isfinite(v) and self.low <= v <= self.high):
            raise ValueError(f"{self.name} must be in [{self.low:g}, {self.high:g}], got {value!r}")
        if self.values is not None and v not in self.values:
            allowed = ", ".join(f"{x:g}" for x in self.values)
            raise ValueError(f"{self.name} must be one of {allowed} here, got {value!r}")
        return v


FS_ACTION_NOTHING, FS_ACTION_HOLD = 0, 2

ROVER_PARAMS = (
    Param("SYSID_MYGCS", 255, 1, 255, INT16,
          doc="the ground station's system id: only its heartbeats and commands count"),
    Param("FS_ACTION", FS_ACTION_HOLD, 0, 4, INT8, values=(FS_ACTION_NOTHING, FS_ACTION_HOLD),
          doc="what a failsafe does: 0 nothing, 2 Hold (RTL and SmartRTL need a home and a map "
              "this vehicle does not simulate)"),
    Param("FS_GCS_ENABLE", 0, 0, 2, INT8,
          doc="GCS failsafe: 0 off (ArduPilot's default), 1 or 2 on (2 would continue an AUTO "
              "mission, which this vehicle has none of)"),
    Param("FS_GCS_TIMEOUT", 5.0, 2.0, 120.0,
          doc="s without a heartbeat from SYSID_MYGCS before the GCS failsafe acts"),
    Param("CRUISE_SPEED", 2.0, 0.0, 100.0,
          doc="m/s, the speed towards a position target (MAVProxy's ``position``)"),
    Param("WP_RADIUS", 2.0, 0.05, 100.0,
          doc="m from a position target within which it counts as reached, and the rover stops"),
    Param("SPEED_MAX", 2.0, 0.0, 2.0,
          doc="m/s, the fastest setpoint obeyed (faster ones are clamped); 0: the drive's limit"),
    Param("ATC_STR_RAT_MAX", math.degrees(4.0), 0.0, math.degrees(4.0),
          doc="deg/s, the fastest turn rate obeyed (faster ones are clamped); 0: the drive's limit"),
)
BY_NAME = {p.name: p for p in ROVER_PARAMS}


def lookup(name: str) -> Param:
    if name not in BY_NAME:
        raise ValueError(f"parameter must be one of {sorted(BY_NAME)}, got {name!r}")
    return BY_NAME[name]


def parse_assignment(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` (``--param``) as a checked (name, value)."""
    name, sep, value = str(text).partition("=")
    if not sep:
        raise ValueError(f"--param must be NAME=VALUE, got {text!r}")
    try:
        return name.strip(), lookup(name.strip()).check(value.strip())
    except ValueError as exc:
        raise ValueError(f"--param: {exc}") from None


class ParamStore:
    """The current values, in a fixed order (the index of PARAM_VALUE)."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self.values = {p.name: float(p.default) for p in ROVER_PARAMS}
        for name, value in (overrides or {}).items():
            self.values[name] = lookup(name).check(value)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value) -> float:
        """Set ``name``; ValueError (and no change) for an unknown name or a refused value."""
        self.values[name] = lookup(name).check(value)
        return self.values[name]

    def index(self, name: str) -> int:
        return list(self.values).index(name)

    def at(self, index: int) -> str | None:
        names = list(self.values)
        return names[index] if 0 <= index < len(names) else None

    def __len__(self) -> int:
        return len(self.values)


def decode_id(raw) -> str:
    """A PARAM_* message's param_id as text (pymavlink gives str or bytes, NUL padded)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()
