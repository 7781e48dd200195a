"""The method registry: every planner is built by name (``--method NAME``).

A method is a config class, a default config, a model builder and a policy builder. Variants
that differ from StepNav only by a config switch are registered as that switch, not as copies.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

_REGISTRY: dict[str, "Method"] = {}


@dataclass(frozen=True)
class Method:
    name: str
    config_cls: type
    default_config: Callable[[], object]
    build_model: Callable  # (config, normalisation) -> torch.nn.Module with .loss(batch, generator)
    build_policy: Callable  # (model, **runtime options) -> Policy
    description: str = ""


def register(method: Method) -> Method:
    if method.name in _REGISTRY:
        raise ValueError(f"method {method.name!r} is already registered")
    _REGISTRY[method.name] = method
    return method


def get(name: str) -> Method:
    _register_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"method must be one of {sorted(_REGISTRY)}, got {name!r}")
    return _REGISTRY[name]


def names() -> list[str]:
    _register_builtin()
    return sorted(_REGISTRY)


_BUILTIN = False


def _register_builtin() -> None:
    global _BUILTIN
    if _BUILTIN:
        return
    _BUILTIN = True
    from stepnav.cfm import CFMConfig
    from stepnav.model import StepNavConfig, StepNavModel
    from stepnav.policy import StepNavPolicy

    def variant(name, description, **changes):
        def default():
            cfg = StepNavConfig()
            cfm = {k[4:]: v for k, v in changes.items() if k.startswith("cfm_")}
            top = {k: v for k, v in changes.items() if not k.startswith("cfm_")}
            if cfm:
                top["cfm"] = dataclasses.replace(cfg.cfm, **cfm)
            return dataclasses.replace(cfg, **top)

        register(Method(name, StepNavConfig, default, StepNavModel, StepNavPolicy, description))

    variant("stepnav", "StepNav: DIFP, success field, structured prior, Reg-CFM")
    variant("stepnav-nodifp", "StepNav without DIFP", difp=False)
    variant("stepnav-gaussian", "Reg-CFM from Gaussian noise", prior_kind="gaussian")
    variant("stepnav-cfm", "CFM without regularisers", cfm_rho=0.0, cfm_kappa=0.0)
    variant("stepnav-cfm-smooth", "CFM with the smoothness term only", cfm_kappa=0.0)
    variant("stepnav-cfm-safe", "CFM with the safety barrier only", cfm_rho=0.0)
    del CFMConfig
