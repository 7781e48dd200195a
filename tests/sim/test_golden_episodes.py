"""The shipped StepNav on fixed test seeds reaches its recorded outcomes exactly.

Episodes repeat exactly on one machine, not across CPUs (floating-point sums differ), so the
records hold only on the machine they were recorded on: ``MACHINE``, the CPU and the versions
``sim.pipelines.provenance.machine`` names. Elsewhere the test says so and skips, a reason
outside the project. Rerecord with the snippet in ``record()`` after a change that is meant to
change episodes, and say why in the commit.
"""

import pytest

from sim.pipelines.evaluate import Job, run_job
from sim.pipelines.provenance import machine

MACHINE = ("AMD EPYC; mujoco 4.0.1, numpy 2.4.6, scipy 1.17.1, ruckig 0.19.4, "
           "torch 2.13.0+cpu")
# test seed -> (outcome, plans, path length in m, sim seconds), basic indoor, 1 torch thread
GOLDEN = {
    32: ("collision", 35, 7.038457687824961, 8.739999999999588),
    192: ("collision", 9, 1.266047108938026, 2.0999999999999903),
    237: ("success", 92, 16.021537375849483, 22.879999999998198),
}


def record(seed: int) -> tuple:
    r = run_job(Job("stepnav", 5, "basic", "indoor", seed, 0, plan_weight=0.3, threads=1))
    return r["outcome"], r["plans"], r["path_length"], r["sim_seconds"]


@pytest.mark.parametrize("seed", sorted(GOLDEN))
def test_the_shipped_stepnav_repeats_its_recorded_episodes(seed):
    here = machine()
    if here != MACHINE:
        pytest.skip(f"outside the project: the records are from {MACHINE!r}, this is {here!r}")
    assert record(seed) == GOLDEN[seed]
