"""The tasks' distributions: deterministic draws, each shift apart from basic in what it moves
and equal to it in the rest."""

import numpy as np
import pytest

import scenarios
from scenarios import randomize
from scenarios.randomize import DISTRIBUTIONS, sample


def _inside(v, span):
    return any(lo <= v <= hi for lo, hi in span)


def _disjoint(a, b):
    """No interval of ``a`` overlaps one of ``b`` (a shared end, drawn with probability 0, is
    allowed: ``stress``'s clutter starts where ``basic``'s ends)."""
    return all(hi1 <= lo2 or hi2 <= lo1 for lo1, hi1 in a for lo2, hi2 in b)


SPANS = {f for f in randomize.Distribution.__dataclass_fields__
         if isinstance(getattr(DISTRIBUTIONS["basic"], f), tuple)
         and isinstance(getattr(DISTRIBUTIONS["basic"], f)[0], tuple)
         and isinstance(getattr(DISTRIBUTIONS["basic"], f)[0][0], float)}
FIELDS = set(randomize.Distribution.__dataclass_fields__) - {"name"}


def _apart(field, a, b) -> bool:
    """Whether distributions ``a`` and ``b`` share no value of ``field``."""
    x, y = getattr(a, field), getattr(b, field)
    if field in SPANS:
        return _disjoint(x, y)
    if field == "texture_families":
        return not set(x) & set(y)
    if field in ("light_count", "pedestrians", "cars"):
        return x[1] < y[0] or y[1] < x[0]
    if field == "fog_probability":
        return {x, y} == {0.0, 1.0}
    return x != y  # camera_offset_m, camera_pitch_jitter_deg: a larger jitter


def test_sampling_is_deterministic():
    a = sample(np.random.default_rng(5), "basic")
    b = sample(np.random.default_rng(5), "basic")
    assert a == b


def test_the_shift_groups_partition_what_the_tasks_move():
    groups = [set(g) for g in randomize.SHIFTS.values()]
    assert all(not a & b for i, a in enumerate(groups) for b in groups[i + 1:])
    assert set().union(*groups) <= FIELDS
    # all that no task shifts: the door, lane and kerb sizes
    assert FIELDS - set().union(*groups) == {"door_width", "lane_width", "kerb_height"}


@pytest.mark.parametrize("task", ["adaptation", "dynamics", "crowd"])
def test_each_task_shifts_its_own_parameters_apart_from_basic_and_keeps_the_rest(task):
    basic, shifted = DISTRIBUTIONS["basic"], DISTRIBUTIONS[task]
    moved = set(randomize.SHIFTS[task])
    for field in sorted(moved):
        assert _apart(field, basic, shifted), field
    for field in sorted(FIELDS - moved):
        assert getattr(shifted, field) == getattr(basic, field), field


def test_the_tasks_shift_in_the_direction_they_name():
    basic = DISTRIBUTIONS["basic"]
    adapt, dyn, crowd = (DISTRIBUTIONS[t] for t in ("adaptation", "dynamics", "crowd"))
    assert basic.light_count[1] < adapt.light_count[0] and adapt.fog_probability == 1.0
    assert max(h for _, h in dyn.tyre_friction) < min(lo for lo, _ in basic.tyre_friction)
    assert min(lo for lo, _ in dyn.latency_s) > max(h for _, h in basic.latency_s)
    assert max(h for _, h in dyn.motor_gain) < min(lo for lo, _ in basic.motor_gain)
    assert dyn.camera_offset_m > basic.camera_offset_m
    assert dyn.camera_pitch_jitter_deg > basic.camera_pitch_jitter_deg
    assert crowd.pedestrians[0] > basic.pedestrians[1] and crowd.cars[0] > basic.cars[1]
    assert min(lo for lo, _ in crowd.clutter_density) >= max(h for _, h in basic.clutter_density)


def test_stress_is_every_shift_at_once():
    basic, stress = DISTRIBUTIONS["basic"], DISTRIBUTIONS["stress"]
    for task, fields in randomize.SHIFTS.items():
        for field in fields:
            if task == "crowd" and field in ("pedestrians", "cars", "sidewalk_width"):
                continue  # crowd's own: stress's touch or overlap basic's
            assert getattr(stress, field) == getattr(DISTRIBUTIONS[task], field), field
    assert stress.pedestrians == (6, 10) and stress.cars == (3, 5)
    assert stress.sidewalk_width == ((2.5, 2.8), (3.5, 4.0))
    assert stress.door_width == basic.door_width


@pytest.mark.parametrize("name", ["basic", "adaptation", "dynamics", "crowd", "stress"])
def test_generated_scenes_draw_from_their_distribution(name):
    d = DISTRIBUTIONS[name]
    for seed in range(4):
        lay = scenarios.generate("indoor" if seed % 2 else "urban", seed, name)
        p = lay.params
        assert p.distribution == name
        assert _inside(p.dynamics.tyre_friction, d.tyre_friction)
        assert _inside(p.dynamics.latency_s, d.latency_s)
        assert _inside(p.dynamics.motor_gain, d.motor_gain)
        assert _inside(p.sensor.fov_deg, d.fov_deg)
        assert _inside(p.sensor.exposure, d.exposure)
        assert _inside(p.geometry.clutter_density, d.clutter_density)
        assert d.pedestrians[0] <= p.geometry.pedestrians <= d.pedestrians[1]
        assert max(abs(v) for v in p.sensor.position_offset) <= d.camera_offset_m
        assert d.light_count[0] <= len(lay.appearance.lights) <= d.light_count[1]
        assert lay.appearance.fog.enabled == (name in ("adaptation", "stress"))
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


def test_every_distribution_has_its_own_fixed_stream():
    assert set(randomize.STREAM) == set(DISTRIBUTIONS)
    assert len(set(randomize.STREAM.values())) == len(randomize.STREAM)
    # the two original distributions keep the streams they had, so their scenes stay the same
    assert randomize.STREAM["basic"] == 1 and randomize.STREAM["stress"] == 0
