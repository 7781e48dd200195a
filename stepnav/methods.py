"""The method registry: every planner is built by name (``--method NAME``).

A method is a config class, a default config, a model builder and a policy builder. Variants
that differ from StepNav only by a config switch are registered as that switch, not as copies.

Checkpoint reuse. ``checkpoint_of`` names the method whose trained checkpoint a method runs
from (None: its own), and ``runtime`` holds the policy options applied on top of it. A variant
that differs only at inference time (the prior type, DIFP off at test time, the field source)
therefore ships no checkpoint: an evaluation loads ``checkpoint_path(name)``, i.e.
``checkpoints/<checkpoint_of>-sim.pt``, through ``load_policy(name)``. Such variants keep
a default config of their own where it is meaningful to train them too (``stepnav-gaussian``
trained from noise); ``stepnav-nodifp``, trained with ``difp=False``, ships its own checkpoint,
and ``stepnav-difp-off`` is the same switch at test time on StepNav's; those with nothing of
their own to train (``trainable=False``) are refused by ``stepnav train``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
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
    checkpoint_of: str | None = None  # the method whose checkpoint this one runs from
    runtime: dict = field(default_factory=dict, hash=False)  # policy options on top of it
    trainable: bool = True  # False: nothing to train that `checkpoint_of` does not already
    # the refinement steps its paper runs it at (None: its variants take their base's; a
    # method with no steps to take, a regression, has none)
    published_steps: int | None = None

    @property
    def base(self) -> str:
        """The method whose checkpoint this one loads."""
        return self.checkpoint_of or self.name


def register(method: Method) -> Method:
    if method.name in _REGISTRY:
        raise ValueError(f"method {method.name!r} is already registered")
    _REGISTRY[method.name] = method
    return method


def unregister(name: str) -> None:
    """Remove a method registered at run time (a plug-in or a test's own), so that it does
    not outlive its user."""
    _register_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"method {name!r} is not registered")
    _REGISTRY.pop(name)


def get(name: str) -> Method:
    _register_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"method must be one of {sorted(_REGISTRY)}, got {name!r}")
    return _REGISTRY[name]


def published_steps(name: str) -> int | None:
    """The refinement steps ``name``'s paper runs it at, or its base method's; None for a
    method without refinement steps (ViNT's regression)."""
    method = get(name)
    if method.published_steps is None and method.checkpoint_of:
        return published_steps(method.checkpoint_of)
    return method.published_steps


def names() -> list[str]:
    _register_builtin()
    return sorted(_REGISTRY)


def shipped() -> list[str]:
    """The methods that need a checkpoint of their own (every other one reuses one of these)."""
    return [n for n in names() if get(n).checkpoint_of is None]


def checkpoint_path(name: str, directory: Path | str = "checkpoints", suffix: str = "sim") -> Path:
    """Where the checkpoint that ``name`` runs from lives: ``<directory>/<base>-<suffix>.pt``."""
    return Path(directory) / f"{get(name).base}-{suffix}.pt"


def load_policy(name: str | None = None, checkpoint: Path | str | None = None, *,
                checkpoints: Path | str = "checkpoints", device: str = "auto", config=None,
                **runtime):
    """The one way to a trained policy.

    ``name`` alone: method ``name`` from the checkpoint it runs from in ``checkpoints``
    (``checkpoint_path``). ``checkpoint`` alone: the method that file was trained as. Both: the
    file must hold ``name`` or the method ``name`` reuses. A given ``config`` must match the
    stored one. The method's runtime options apply, then ``runtime`` (steps, seed, ...)
    overrides them."""
    from stepnav import checkpoint as checkpoints_
    from stepnav.config import from_dict, to_dict
    from stepnav.nets.normalisation import Normalisation

    if name is None and checkpoint is None:
        raise ValueError("load_policy needs a method name, a checkpoint file, or both")
    spec = None if name is None else get(name)
    path = Path(checkpoint) if checkpoint is not None else checkpoint_path(name, checkpoints)
    if not path.is_file():
        hint = "" if spec is None else (f" (train it with: stepnav train --method {spec.base} "
                                        f"--out {path})")
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist{hint}")
    ck = checkpoints_.load(path, config=None if config is None else to_dict(config),
                           config_cls=None if config is None else type(config))
    if spec is None:
        spec = get(ck.get("method"))
    elif ck.get("method") not in (spec.name, spec.base):
        raise ValueError(f"checkpoint {str(path)!r} holds method {ck.get('method')!r}; "
                         f"{spec.name!r} runs from a checkpoint of {spec.base!r}")
    trained = get(ck["method"])
    model = trained.build_model(from_dict(trained.config_cls, ck["config"]),
                                from_dict(Normalisation, ck["normalisation"]))
    model.load_state_dict(ck["model"])
    return spec.build_policy(model, device=device, **{**spec.runtime, **runtime})


def untrained_policy(name: str, device: str = "auto", config=None, normalisation=None, seed: int = 0,
                     **runtime):
    """Policy ``name`` with freshly initialised weights (smoke tests, latency benchmarks)."""
    from stepnav.nets.normalisation import Normalisation

    spec = get(name)
    model = spec.build_model(config if config is not None else spec.default_config(),
                             normalisation or Normalisation())
    return spec.build_policy(model, device=device, seed=seed, **{**spec.runtime, **runtime})


def check_runtime(runtime: str, names) -> str:
    """``runtime``, or ValueError unless it is one (``stepnav.runtime``) and every learned
    method of ``names`` ("expert" plans on the map) runs from a checkpoint whose networks the
    exported graphs hold in full."""
    from stepnav.runtime import ONNX_METHODS, check_runtime as check

    check(runtime)
    if runtime != "torch":
        other = [m for m in names if m != "expert" and get(m).base not in ONNX_METHODS]
        if other:
            raise ValueError(f"runtime {runtime!r} runs {', '.join(ONNX_METHODS)} and their "
                             f"variants; {', '.join(other)} run on 'torch' only")
    return runtime


_BUILTIN = False


def _register_builtin() -> None:
    global _BUILTIN
    if _BUILTIN:
        return
    _BUILTIN = True
    from stepnav.baselines.flownav import FlowNavConfig, FlowNavModel
    from stepnav.baselines.navibridger import NaviBridgerConfig, NaviBridgerModel
    from stepnav.baselines.nomad import NoMaDConfig, NoMaDModel
    from stepnav.baselines.policy import BaselinePolicy
    from stepnav.baselines.vint import ViNTConfig, ViNTModel
    from stepnav.nets.model import StepNavConfig, StepNavModel
    from stepnav.planning.relax import RelaxConfig
    from stepnav.policy import StepNavPolicy

    def variant(name, description, checkpoint_of=None, runtime=None, trainable=True, **changes):
        def default():
            cfg = StepNavConfig()
            cfm = {k[4:]: v for k, v in changes.items() if k.startswith("cfm_")}
            top = {k: v for k, v in changes.items() if not k.startswith("cfm_")}
            if cfm:
                top["cfm"] = dataclasses.replace(cfg.cfm, **cfm)
            return dataclasses.replace(cfg, **top)

        # StepNav's paper runs it and its ablations at 5 steps
        register(Method(name, StepNavConfig, default, StepNavModel, StepNavPolicy, description,
                        checkpoint_of, dict(runtime or {}), trainable, published_steps=5))

    variant("stepnav", "StepNav: DIFP, success field, structured prior, Reg-CFM")
    # trained on their own: the recipe's DIFP ablation (recipes/stepnav-sim.toml, train-nodifp)
    variant("stepnav-nodifp", "StepNav trained without DIFP (the per-frame MLP kept)", difp=False)
    # inference-time variants: run from the stepnav checkpoint
    variant("stepnav-difp-off", "StepNav with DIFP switched off at test time (the stepnav "
            "checkpoint)", checkpoint_of="stepnav", runtime={"difp": False}, trainable=False)
    variant("stepnav-gaussian", "Reg-CFM from Gaussian noise", checkpoint_of="stepnav",
            runtime={"prior_kind": "gaussian"}, prior_kind="gaussian")
    variant("stepnav-peaks", "Reg-CFM from one plan through the field's peaks",
            checkpoint_of="stepnav", runtime={"prior_kind": "peaks"}, trainable=False)
    variant("stepnav-depthfield", "structured prior on a traversability field from the depth "
            "camera (PolicyObservation.depth) instead of the learned field",
            checkpoint_of="stepnav", runtime={"field_source": "depth"}, trainable=False)
    variant("stepnav-mapfield", "structured prior on the privileged map field (the learned "
            "field's training label, with the moving agents; simulation only) instead of the "
            "learned field", checkpoint_of="stepnav", runtime={"field_source": "map"},
            trainable=False)
    variant("stepnav-mapfield-static", "the map-field variant on the static map only, without "
            "the agents (as the shipped model's data labelled it)", checkpoint_of="stepnav",
            runtime={"field_source": "static-map"}, trainable=False)
    variant("stepnav-unrelaxed", "StepNav with each plan executed as refined, without the "
            "relaxation on the field (stepnav.planning.relax)", checkpoint_of="stepnav",
            runtime={"relax": None}, trainable=False)
    variant("stepnav-depthrelax", "StepNav with each plan relaxed also clear of the obstacles "
            "the depth camera sees (walls in view, walkers, cars: "
            "stepnav.planning.depth_field.obstacle_field); prior and refinement on the learned field",
            checkpoint_of="stepnav", runtime={"relax_depth": True}, trainable=False)
    variant("stepnav-depthsafe", "stepnav-depthrelax whose plans also end short of the first "
            "obstacle the depth camera sees in their way (stepnav.planning.stop_short), so that the base "
            "stops before it", checkpoint_of="stepnav",
            runtime={"relax_depth": True, "stop_depth": True}, trainable=False)
    # training-time variants: a checkpoint each
    variant("stepnav-regress", "direct waypoint regression instead of a field, refined by "
            "Reg-CFM", field_kind="regress")
    variant("stepnav-ddim", "DDPM-trained refinement sampled by DDIM from the structured prior",
            refinement="ddim")
    variant("stepnav-cfm", "CFM without regularisers", cfm_rho=0.0, cfm_kappa=0.0)
    variant("stepnav-cfm-smooth", "CFM with the smoothness term only", cfm_kappa=0.0)
    variant("stepnav-cfm-safe", "CFM with the safety barrier only", cfm_rho=0.0)

    # published steps: NoMaD's 10 DDIM steps, NaviBridger's 10 Heun steps, FlowNav's 2 Euler
    # steps of its paper (its code defaults to 10); ViNT regresses
    for name, cls, model, text, steps in (
            ("vint", ViNTConfig, ViNTModel, "ViNT-style deterministic transformer regression",
             None),
            ("nomad", NoMaDConfig, NoMaDModel, "NoMaD-style DDPM, cosine schedule, DDIM sampling",
             10),
            ("navibridger", NaviBridgerConfig, NaviBridgerModel,
             "NaviBridger-style diffusion bridge from a CVAE or angle-class prior", 10),
            ("flownav", FlowNavConfig, FlowNavModel, "FlowNav-style CFM from Gaussian noise", 2)):
        register(Method(name, cls, cls, model, BaselinePolicy, text, published_steps=steps))
        # the same smoothing as StepNav's plan relaxation, for a comparison on equal terms
        register(Method(f"{name}-smoothed", cls, cls, model, BaselinePolicy,
                        f"{name} with each plan smoothed as StepNav's are (stepnav.planning.relax)",
                        checkpoint_of=name, runtime={"relax": RelaxConfig()}, trainable=False))
        register(Method(f"{name}-depthsafe", cls, cls, model, BaselinePolicy,
                        f"{name}-smoothed kept clear of and stopped short of what the depth "
                        "camera sees, as stepnav-depthsafe (stepnav.planning.depth_guard)",
                        checkpoint_of=name, runtime={"relax": RelaxConfig(), "relax_depth": True,
                                                     "stop_depth": True}, trainable=False))
