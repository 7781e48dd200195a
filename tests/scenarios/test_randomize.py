"""The two distributions: deterministic draws, and adaptation shifted away from basic."""

import numpy as np
import pytest

import scenarios
from scenarios import randomize
from scenarios.randomize import DISTRIBUTIONS, sample


def _inside(v, span):
    return any(lo <= v <= hi for lo, hi in span)


def _disjoint(a, b):
    return all(hi1 < lo2 or hi2 < lo1 for lo1, hi1 in a for lo2, hi2 in b)


def test_sampling_is_deterministic():
    a = sample(np.random.default_rng(5), "basic")
    b = sample(np.random.default_rng(5), "basic")
    assert a == b


@pytest.mark.parametrize("field", ["saturation", "value", "contrast", "light_diffuse",
                                   "light_elevation_deg", "light_tint", "ambient", "fog_start_m",
                                   "fog_end_m", "tyre_friction", "latency_s", "fov_deg",
                                   "noise_std", "blur_sigma", "exposure", "motor_gain",
                                   "mass_scale"])
def test_adaptation_ranges_are_disjoint_from_basic(field):
    assert _disjoint(getattr(DISTRIBUTIONS["basic"], field),
                     getattr(DISTRIBUTIONS["adaptation"], field))


def test_adaptation_shifts_every_appearance_parameter():
    basic, adapt = DISTRIBUTIONS["basic"], DISTRIBUTIONS["adaptation"]
    assert not set(basic.texture_families) & set(adapt.texture_families)
    assert basic.light_count[1] < adapt.light_count[0]
    assert basic.fog_probability == 0.0 and adapt.fog_probability == 1.0
    assert max(h for _, h in adapt.tyre_friction) < min(lo for lo, _ in basic.tyre_friction)
    assert min(lo for lo, _ in adapt.latency_s) > max(h for _, h in basic.latency_s)
    assert adapt.camera_offset_m > basic.camera_offset_m
    assert adapt.camera_pitch_jitter_deg > basic.camera_pitch_jitter_deg


@pytest.mark.parametrize("name", ["basic", "adaptation"])
def test_generated_scenes_draw_from_their_distribution(name):
    d = DISTRIBUTIONS[name]
    for seed in range(4):
        lay = scenarios.generate("indoor" if seed % 2 else "urban", seed, name)
        p = lay.params
        assert p.distribution == name
        assert _inside(p.dynamics.tyre_friction, d.tyre_friction)
        assert _inside(p.dynamics.latency_s, d.latency_s)
        assert _inside(p.sensor.fov_deg, d.fov_deg)
        assert _inside(p.sensor.exposure, d.exposure)
        assert max(abs(v) for v in p.sensor.position_offset) <= d.camera_offset_m
        assert d.light_count[0] <= len(lay.appearance.lights) <= d.light_count[1]
        assert lay.appearance.fog.enabled == (name == "adaptation")
        assert _inside(lay.appearance.ambient, d.ambient)
        families = {(m.builtin, m.mark) for m in lay.materials if m.mark != "none" or m.builtin != "flat"}
        assert families <= set(d.texture_families) | {(m.builtin, "none") for m in lay.materials}
        for m in lay.materials:
            if (m.builtin, m.mark) in d.texture_families or m.builtin == "flat":
                continue
            pytest.fail(f"material {m.name} uses {m.builtin}/{m.mark}, not a {name} family")


def test_draw_picks_from_the_union_of_intervals():
    rng = np.random.default_rng(0)
    values = np.array([randomize.draw(rng, ((0.0, 1.0), (3.0, 4.0))) for _ in range(2000)])
    assert ((values <= 1.0) | (values >= 3.0)).all()
    assert 0.4 < (values >= 3.0).mean() < 0.6


def test_unknown_distribution_is_refused():
    with pytest.raises(ValueError, match="randomization"):
        randomize.distribution("hard")
