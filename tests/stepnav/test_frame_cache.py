"""The frame cache is exact: plans with it are bit-identical to plans without it."""

import numpy as np
import pytest

from stepnav import methods
from stepnav.frame_cache import FrameEncoder, frame_key
from stepnav.plan import PolicyObservation
from tiny_methods import tiny_config


def rolling(count=9, seed=0):
    """Observations as the navigator makes them: a fresh context array per plan, the newest
    frame new each time, the first plans padded with the oldest view."""
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 255, (count, 60, 80, 3), dtype=np.uint8)
    goal = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    out = []
    for i in range(count):
        idx = [max(j, 0) for j in range(i - 3, i + 1)]
        out.append(PolicyObservation(np.stack([frames[j] for j in idx]), goal_image=goal,
                                     goal_position=np.array([2.0 + 0.1 * i, 0.3]), speed=0.2))
    return out


@pytest.mark.parametrize("name,runtime", [("stepnav", {}), ("nomad", {"eta": 1.0}),
                                          ("stepnav-gaussian", {})])
def test_cached_plans_are_bit_identical_to_uncached_ones(name, runtime):
    cached = methods.untrained_policy(name, device="cpu", config=tiny_config(name), seed=3,
                                      **runtime)
    plain = methods.get(name).build_policy(cached.model, device="cpu", seed=3,
                                           frame_cache=False, **{**methods.get(name).runtime,
                                                                 **runtime})
    for ob in rolling():
        a, b = cached.plan(ob, steps=3), plain.plan(ob, steps=3)
        assert np.array_equal(a.waypoints, b.waypoints)
        assert np.array_equal(a.priors, b.priors) and np.array_equal(a.weights, b.weights)
        assert np.array_equal(a.field, b.field)
    # 9 plans of 5 frames: 9 new context frames and one goal image were encoded, no more
    assert cached.frames.misses == 10 and cached.frames.hits == 9 * 5 - 10
    assert plain.frames.hits == 0 and plain.frames.misses == 9 * 5


def test_the_key_is_the_content_not_the_array():
    policy = methods.untrained_policy("stepnav", device="cpu", config=tiny_config("stepnav"))
    fresh = methods.get("stepnav").build_policy(policy.model, device="cpu", frame_cache=False)
    ob = rolling(4)[-1]
    policy.plan(ob)
    ob.context[-1] = 255 - ob.context[-1]  # the same array, changed in place: a new frame
    assert np.array_equal(policy.plan(ob).waypoints, fresh.plan(ob).waypoints)
    assert frame_key(ob.context[0]) != frame_key(ob.context[-1])
    assert frame_key(ob.context[0]) == frame_key(ob.context[0].copy())
    assert frame_key(ob.context[0]) != frame_key(ob.context[0].reshape(80, 60, 3))


def test_a_crc_collision_costs_an_encoding_not_a_wrong_feature(monkeypatch):
    import stepnav.frame_cache as fc

    policy = methods.untrained_policy("stepnav", device="cpu", config=tiny_config("stepnav"))
    fresh = methods.get("stepnav").build_policy(policy.model, device="cpu", frame_cache=False)
    monkeypatch.setattr(fc, "frame_key", lambda frame: "every frame collides")
    for ob in rolling(5):
        assert np.array_equal(policy.plan(ob).waypoints, fresh.plan(ob).waypoints)


def test_the_cache_is_bounded_and_can_be_cleared():
    policy = methods.untrained_policy("stepnav", device="cpu", config=tiny_config("stepnav"))
    enc = FrameEncoder(policy.model.encoder, 32, policy.device, capacity=6)
    for ob in rolling(12):
        feats = enc.features([ob])
        assert feats.shape == (1, 5, policy.cfg.encoder.dim)
        assert len(enc._store) <= 6
    enc.clear()
    assert len(enc._store) == 0
    with pytest.raises(ValueError, match="capacity"):
        FrameEncoder(policy.model.encoder, 32, policy.device, capacity=0)
