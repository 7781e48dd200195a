"""``stepnav hil sim-vehicle`` in a process of its own, on free loopback ports: the vehicle that
``stepnav hil eval`` drives, one per episode, and the one the HIL tests start."""

from __future__ import annotations

import json
import select
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux's PR_SET_PDEATHSIG), so a
    killed evaluation leaves no vehicle serving behind it."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the vehicle then outlives a killed parent
        pass


class SimVehicleProcess:
    """The simulated vehicle started with ``args`` on ``udpin:127.0.0.1:0`` and a free camera
    port; its stderr goes to ``log``. ``info`` is the line it announces itself with (its
    addresses, and a scene's start and goal); ``finish()`` stops it and returns its counters."""

    def __init__(self, *args: str, log: Path, start_timeout: float = 120.0):
        self.log_path = Path(log)
        self._err = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, "-m", "stepnav.cli", "hil", "sim-vehicle",
                                      "--listen", "udpin:127.0.0.1:0", "--camera-port", "0", *args],
                                     stdout=subprocess.PIPE, stderr=self._err, text=True, cwd=ROOT,
                                     preexec_fn=_die_with_parent)
        self.summary: dict | None = None
        ready, _, _ = select.select([self.proc.stdout], [], [], start_timeout)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.kill()
            raise RuntimeError(f"the simulated vehicle did not start within {start_timeout:g} s:\n"
                               + self.log_path.read_text()[-3000:])
        self.info = json.loads(line)
        self.port = int(self.info["mavlink"].rsplit(":", 1)[1])
        self.camera: str | None = self.info["camera"]
        self.lossless: str | None = self.info.get("lossless")  # the same frames as PNG
        self.depth: str | None = self.info.get("depth")
        self.agents: str | None = self.info.get("agents")  # a scene's moving agents (privileged)

    @property
    def connect(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def finish(self, timeout: float = 10.0) -> dict:
        """SIGTERM, then the summary it prints on the way out (once; later calls return it)."""
        if self.summary is None:
            self.proc.send_signal(signal.SIGTERM)
            out, _ = self.proc.communicate(timeout=timeout)
            self._err.close()
            lines = [ln for ln in out.splitlines() if ln.startswith('{"summary"')]
            if not lines:
                raise RuntimeError("the simulated vehicle stopped without its summary:\n"
                                   + self.log_path.read_text()[-3000:])
            self.summary = json.loads(lines[-1])["summary"]
        return self.summary

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._err.close()

    def __enter__(self) -> SimVehicleProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.kill()

