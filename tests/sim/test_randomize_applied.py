"""Command latency and the image sensor model, on the real simulator."""

import numpy as np
import pytest

from sim.base import SimBase, SimConfig
from sim.pipelines.noise import CommandNoise
from sim.randomize import PerturbedBase
from sim.world import compose, flat_arena


@pytest.fixture(scope="module")
def sim():
    base = SimBase(compose(flat_arena()), SimConfig())
    yield base
    base.close()


def _first_motion(base, sim, latency):
    base.reset((0.0, 0.0, 0.0))
    base.command(1.0, 0.0)
    for _ in range(50):
        base.advance(0.02)
        if np.any(sim.world.data.ctrl != 0):
            return sim.time
    return None


def test_commands_arrive_after_the_latency(sim):
    assert _first_motion(PerturbedBase(sim, 0.0), sim, 0.0) == pytest.approx(0.02)
    # Commanded at t = 0, 0.1 s late: in force from 0.1 s on (seen at the end of that period).
    assert _first_motion(PerturbedBase(sim, 0.1), sim, 0.1) == pytest.approx(0.12)


def test_delayed_commands_keep_their_order_and_timing(sim):
    base = PerturbedBase(sim, 0.05)
    base.reset((0.0, 0.0, 0.0))
    seen = []
    for i in range(10):
        base.command(0.1 * (i + 1), 0.0)
        base.advance(0.02)
        seen.append(sim.world.data.ctrl[0])
    # Command i, sent at 0.02 i, is due at 0.02 i + 0.05: at the end of period k the newest
    # command in force is k - 2.
    assert seen[:2] == [0.0, 0.0]
    np.testing.assert_allclose(seen[2:], [0.1 * (i + 1) / 0.098 for i in range(8)], rtol=1e-6)


def test_stop_is_immediate(sim):
    base = PerturbedBase(sim, 0.2)
    base.reset((0.0, 0.0, 0.0))
    base.command(1.0, 0.0)
    base.advance(0.3)
    base.stop()
    base.advance(0.3)  # the queue was dropped: nothing restarts the wheels
    assert np.all(sim.world.data.ctrl == 0)


def test_image_filter_runs_once_per_frame_and_is_seeded(sim):
    calls = []

    def noisy(rgb, rng):
        calls.append(1)
        return np.clip(rgb.astype(int) + rng.integers(-20, 21, rgb.shape), 0, 255).astype(np.uint8)

    images = []
    for _ in range(2):
        base = PerturbedBase(sim, 0.0, image_filter=noisy, seed=7)
        base.reset((0.0, 0.0, 0.0))
        first = base.observe().image
        assert base.observe().image is first  # the same frame is not filtered twice
        images.append(first)
    assert len(calls) == 2
    np.testing.assert_array_equal(images[0], images[1])
    assert np.abs(images[0].astype(int) - sim.observe().image.astype(int)).mean() > 5


def test_bad_latency(sim):
    with pytest.raises(ValueError, match="latency"):
        PerturbedBase(sim, -0.1)


def _drive(noisy, sim, v, seconds):
    noisy.reset((0.0, 0.0, 0.0))
    offsets = []
    for _ in range(int(round(seconds / 0.02))):
        noisy.command(v, 0.0)
        noisy.advance(0.02)
        offsets.append(noisy.offset)
    return np.array(offsets), sim.pose()


def test_command_noise_is_an_ou_process_of_the_given_std(sim):
    offsets, _ = _drive(CommandNoise(sim, sigma=0.3, tau=0.5, seed=3), sim, 0.5, 100.0)
    assert offsets.std() == pytest.approx(0.3, rel=0.25)
    lag = int(round(0.5 / 0.02))  # one correlation time: autocorrelation exp(-1)
    rho = np.corrcoef(offsets[:-lag], offsets[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1.0), abs=0.15)


def test_command_noise_turns_the_robot_and_is_seeded(sim):
    a, pose_a = _drive(CommandNoise(sim, sigma=0.3, seed=1), sim, 0.5, 6.0)
    b, pose_b = _drive(CommandNoise(sim, sigma=0.3, seed=1), sim, 0.5, 6.0)
    _, clean = _drive(CommandNoise(sim, sigma=0.0, seed=1), sim, 0.5, 6.0)
    assert np.array_equal(a, b) and np.allclose(pose_a, pose_b)
    assert abs(clean[1]) < 0.02 and abs(clean[2]) < 0.01
    assert abs(pose_a[2]) > 0.05  # the drift shows in the heading


def test_command_noise_does_not_turn_a_stopped_robot(sim):
    noisy = CommandNoise(sim, sigma=0.5, seed=2)
    _, pose = _drive(noisy, sim, 0.0, 3.0)
    assert abs(noisy.offset) > 0 and abs(pose[2]) < 1e-3


@pytest.mark.parametrize("kw", [dict(sigma=-0.1), dict(sigma=float("nan")), dict(sigma=0.1, tau=0.0)])
def test_bad_command_noise(sim, kw):
    with pytest.raises(ValueError, match="sigma|tau"):
        CommandNoise(sim, **kw)
