"""Suite-wide settings, and the rule that a shipped feature cannot quietly skip its tests in CI.

Under ``CI=true`` (set by .ci/run) every skip is turned into a failure: a skip there means that a
dependency the project ships (``make test`` installs the ``test``, ``export``, ``cluster`` and
``vjepa`` extras: pytest, onnxruntime, ray, transformers) went missing, so the feature would go
untested without anyone noticing. That covers a skip while a test runs or sets up
(``pytest.skip``, ``pytest.importorskip``, ``skip``/``skipif`` marks) and a whole module skipped
at import (a module-level ``pytest.importorskip``), which is reported as one failing item named
``<module>::skipped-at-import``. Expected failures (``xfail``) are not skips and stay as they are.

A skip for a reason outside the project, one that CI cannot be expected to provide (no CUDA
device, no display), stays a skip when it says so in either of two ways:

- the test carries ``@pytest.mark.allow_skip("why")``, or
- the skip reason starts with ``ALLOWED_PREFIX``, ``"outside the project: "``, e.g.
  ``pytest.skip("outside the project: no CUDA device")``; this is the only way for a module
  skipped at import, whose marks cannot be read.

Outside CI nothing changes: a developer without, say, ray sees the skip and its reason.
"""

import io
import logging
import os
import subprocess
from contextlib import redirect_stderr, redirect_stdout

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ALLOWED_PREFIX = "outside the project: "


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() == "true"


def _skip_reason(longrepr) -> str:
    """The reason of a skip report (its longrepr is (path, line, message) for skips)."""
    message = longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
    return message.removeprefix("Skipped: ")


def _failure(reason: str) -> str:
    return (f"CI=true: this skip is a failure, since it leaves a feature the project ships "
            f"untested: {reason!r}. Install what it needs (make test installs the extras), or, "
            f"for a reason outside the project, mark the test allow_skip or start the reason "
            f"with {ALLOWED_PREFIX!r} (tests/conftest.py).")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.skipped and not hasattr(report, "wasxfail") and _in_ci():
        reason = _skip_reason(report.longrepr)
        if item.get_closest_marker("allow_skip") is None and not reason.startswith(ALLOWED_PREFIX):
            report.outcome = "failed"
            report.longrepr = _failure(reason)
    return report


class _SkippedAtImport(pytest.Item):
    """Stands for a module that skipped itself at import, and fails with the reason."""

    def __init__(self, *, reason: str, **kw):
        super().__init__(**kw)
        self.reason = reason

    def runtest(self):
        raise _SkipInCI(_failure(self.reason))

    def repr_failure(self, excinfo, style=None):
        return str(excinfo.value)

    def reportinfo(self):
        return self.path, None, self.name


class _SkipInCI(Exception):
    pass


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    report = yield
    if report.outcome == "skipped" and isinstance(collector, pytest.Module) and _in_ci():
        reason = _skip_reason(report.longrepr)
        if not reason.startswith(ALLOWED_PREFIX):
            item = _SkippedAtImport.from_parent(collector, name="skipped-at-import", reason=reason)
            return pytest.CollectReport(report.nodeid, "passed", None, [item])
    return report


def _stepnav_in_process(*args: str, **_subprocess_kw) -> subprocess.CompletedProcess:
    """``stepnav ARGS...`` through ``stepnav.cli.main`` in this process, its output captured."""
    from stepnav.cli import main

    out, err = io.StringIO(), io.StringIO()
    handlers, level = logging.root.handlers[:], logging.root.level
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse and the handlers' refusals exit
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        finally:  # a command's logging.basicConfig would keep writing to this call's stderr
            logging.root.handlers[:], logging.root.level = handlers, level
    return subprocess.CompletedProcess(["stepnav", *args], code or 0, out.getvalue(), err.getvalue())


@pytest.fixture
def stepnav_in_process():
    """The command line without a process start (about 2 s each): for the refusal tests' many
    cases, which refuse at the boundary before any work, so they print in this process what a
    process would. Each such test still runs one case in a fresh process, where the exit status
    and the absence of a traceback are the real command's. An exception that escapes the
    command fails the test, as a traceback would."""
    return _stepnav_in_process
