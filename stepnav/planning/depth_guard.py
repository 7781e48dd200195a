"""The last stage of every policy: relax each plan, and keep it clear of what depth sees.

StepNav's policy and the baselines' end the same way. Each refined plan is relaxed
(``stepnav.planning.relax``) on the policy's field, or smoothed only when there is none. With
``relax_depth`` the field it is relaxed on is capped by the obstacles in the depth image
(``stepnav.planning.depth_field.obstacle_field``), so that the plan moves aside from walkers, cars and
walls in view. With ``stop_depth`` it is then cut short of the first of them in its way
(``stepnav.planning.stop_short``), so that the base stops before it. One place for this, so that a
baseline with the same switches gets exactly StepNav's treatment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from stepnav.plan import PolicyObservation
from stepnav.planning.depth_field import DepthFieldConfig, obstacle_field
from stepnav.planning.field_grid import FieldGrid
from stepnav.planning.relax import RelaxConfig, check_relax, relax_plan
from stepnav.planning.stop_short import stop_short


@dataclass(frozen=True)
class PlanFinish:
    relax: RelaxConfig | None = RelaxConfig()
    relax_depth: bool = False
    stop_depth: bool = False
    depth: DepthFieldConfig = DepthFieldConfig()

    def __post_init__(self):
        check_relax(self.relax)
        for name in ("relax_depth", "stop_depth"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.relax_depth and self.relax is None:
            raise ValueError("relax_depth=True needs a relaxation: relax must be a RelaxConfig")

    @property
    def needs_depth(self) -> bool:
        return self.relax_depth or self.stop_depth

    def obstacles(self, observations: Sequence[PolicyObservation],
                  grid: FieldGrid) -> list[np.ndarray] | None:
        """Each observation's obstacle field, or None when neither switch is on."""
        if not self.needs_depth:
            return None
        if any(ob.depth is None for ob in observations):
            why = "relax_depth=True" if self.relax_depth else "stop_depth=True"
            raise ValueError(f"{why} needs PolicyObservation.depth, an (H, W) depth image in "
                             "metres (render it with the camera's depth=True); this "
                             "observation has none")
        return [obstacle_field(ob.depth, grid, self.depth) for ob in observations]

    def __call__(self, plans: np.ndarray, fields: Sequence[np.ndarray | None],
                 observations: Sequence[PolicyObservation], grid: FieldGrid) -> np.ndarray:
        """(B, K, 2) plans finished; ``fields[i]`` the field plan i was planned on, or None."""
        seen = self.obstacles(observations, grid)
        if self.relax is not None:
            on = list(fields)
            if self.relax_depth:
                on = [s if f is None else np.minimum(f, s) for f, s in zip(on, seen)]
            plans = np.stack([relax_plan(p, self.relax, f, grid) for p, f in zip(plans, on)])
        if self.stop_depth:
            plans = np.stack([stop_short(p, s, grid) for p, s in zip(plans, seen)])
        return plans
