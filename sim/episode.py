"""One episode's world: a generated scene, the Jackal in it, the agents moving, the domain shift
applied, and the route with its goal images. Collection and evaluation both start here."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import scenarios
from scenarios.layout import SceneLayout
from sim import scene
from sim.base import SimBase, SimConfig
from sim.camera import CameraConfig
from sim.randomize import PerturbedBase, perturbed
from stepnav.navigator import Waypoint


@dataclass
class EpisodeWorld:
    layout: SceneLayout
    sim: SimBase  # the simulator itself, for privileged reads (pose, time, contacts)
    base: PerturbedBase  # what the navigator drives: latency and the image sensor applied
    route: list[Waypoint]
    agents: scene.AgentDriver

    def close(self) -> None:
        self.sim.close()


def build(kind: str, seed: int, randomization: str = "basic",
          camera: CameraConfig = CameraConfig(), goal_images: bool = True) -> EpisodeWorld:
    layout = scenarios.generate(kind, seed, randomization)
    world = scene.world(layout, camera)
    agents = scene.AgentDriver(world, layout)
    sim = SimBase(world, SimConfig(camera=world.camera), on_step=agents.update)
    base = perturbed(sim, layout, seed)
    base.reset(layout.start.as_tuple())
    route = []
    for pose in layout.route:
        image = sim.view_from(pose.as_tuple()) if goal_images else None
        route.append(Waypoint(np.array(pose.as_tuple()[:2]), image))
    return EpisodeWorld(layout, sim, base, route, agents)
