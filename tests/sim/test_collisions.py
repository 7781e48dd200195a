"""The collision breakdown: every obstacle geom of a generated scene classifies as what the
generator made it, and the report's table counts the episodes' first contacts."""

import numpy as np
import pytest

import scenarios
from sim import scene
from sim.pipelines.collisions import CLASSES, PARTS, classify, part, struck
from sim.pipelines.report import collisions_table
from sim.world import ROBOT_PREFIX

# what each primitive category and agent kind of scenarios/ counts as
EXPECTED = {"wall": "structure", "building": "structure", "kerb": "structure",
            "fence": "structure", "car": "car", "pedestrian": "walker"}


@pytest.mark.parametrize("kind,seed", [("indoor", 3), ("urban", 3), ("urban", 11)])
def test_every_obstacle_geom_of_a_scene_classifies_as_its_category(kind, seed):
    layout = scenarios.generate(kind, seed, "basic")
    w = scene.world(layout)
    m = w.model
    category = {p.name: p.category for p in layout.primitives}
    category.update({f"{a.name}/{p.name}": a.kind for a in layout.agents for p in a.parts})
    robot, obstacle = w.robot_geoms(), ~w.ground_geoms()
    seen, parts = set(), set()
    for g in np.flatnonzero(obstacle):
        name = m.geom(g).name
        if robot[g]:  # the geoms of the base that can touch an obstacle
            assert name.startswith(ROBOT_PREFIX)
            parts.add(part(name))
            continue
        got = struck(name)
        assert got == EXPECTED.get(category[name], "object"), (name, category[name])
        seen.add(got)
    assert "structure" in seen and "object" in seen
    assert kind == "indoor" or "walker" in seen
    assert ("car" in seen) == any(c == "car" for c in category.values())
    assert parts == {"front", "rear", "chassis"}


def test_a_contact_pair_classifies_in_either_order():
    pair = ("jackal/rear_left_hull", "walker2/body")
    assert classify(pair) == classify(pair[::-1]) == ("walker", "rear")
    assert classify(("wall31", "jackal/front_right_hull")) == ("structure", "front")
    assert classify(("jackal/chassis", "mystery")) == ("unknown", "chassis")


@pytest.mark.parametrize("contact", [("wall1",), ("wall1", "wall2"),
                                     ("jackal/chassis", "jackal/rear_left_hull"), "wall1", None])
def test_a_contact_that_is_not_the_base_against_the_scene_is_refused(contact):
    with pytest.raises(ValueError, match="contact must"):
        classify(contact)


def test_the_table_counts_first_contacts_by_what_and_where():
    def row(seed, outcome, contacts=(), seconds=10.0):
        return dict(method="m", steps=5, task="basic", kind="indoor", seed=seed,
                    outcome=outcome, contacts=[list(c) for c in contacts], sim_seconds=seconds,
                    path_length=2.0, shortest_path_length=8.0)

    rows = [row(0, "success"), row(1, "timeout"),
            row(2, "collision", [("jackal/front_left_hull", "wall3"),
                                 ("walker0/body", "jackal/chassis")], 4.0),
            row(3, "collision", [("walker0/body", "jackal/rear_right_hull")], 6.0),
            row(4, "collision", [("jackal/front_right_hull", "c12_pot")], 20.0)]
    text = collisions_table(rows, ("m",), 5, ("basic",), ("indoor",))
    head, _, line = text.splitlines()
    assert head.split(" | ")[4:4 + len(CLASSES)] == list(CLASSES)
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3] == "3 of 5"
    what = dict(zip(CLASSES, map(int, cells[4:4 + len(CLASSES)])))
    where = dict(zip(PARTS, map(int, cells[4 + len(CLASSES):4 + len(CLASSES) + len(PARTS)])))
    assert what == {"walker": 1, "car": 0, "structure": 1, "object": 1, "unknown": 0}
    assert where == {"front": 2, "rear": 1, "chassis": 0, "elsewhere": 0}
    assert cells[-2:] == ["6.0", "0.25"]
