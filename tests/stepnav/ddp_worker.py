"""Trains tiny methods for tests/stepnav/test_distributed_training.py, under torchrun or alone:
``python ddp_worker.py DATA OUT EPOCHS BATCH METHOD...`` writes OUT/METHOD.pt, and rank 0 also
OUT/METHOD.json (the summary); each rank logs to OUT/METHOD.rankR.log.

``exact`` is ViNT without batch norm and without goal dropout: its loss is a deterministic
function of the weights and the batch, so a world of two must reproduce one process to
rounding. The other methods draw noise per rank and normalise each rank's share on its own,
and so only come close.
"""

import dataclasses
import json
import os
import sys
from pathlib import Path

from torch import nn

sys.path.insert(0, str(Path(__file__).parent))

from stepnav import methods  # noqa: E402
from stepnav.training.train import TrainConfig, train  # noqa: E402
from tiny_methods import tiny_config  # noqa: E402


def _register_exact() -> None:
    vint = methods.get("vint")

    def build(cfg, norm):
        model = vint.build_model(cfg, norm)
        enc = model.context_encoder.encoder
        enc.body = nn.Sequential(*[nn.Identity() if isinstance(m, nn.BatchNorm2d) else m
                                   for m in enc.body])
        return model

    methods.register(dataclasses.replace(vint, name="exact", build_model=build))


def run(data: Path, out: Path, epochs: int, batch: int, method: str) -> dict:
    if method == "exact":
        _register_exact()
        config = dataclasses.replace(tiny_config("vint"), goal_dropout=0.0)
    else:
        config = tiny_config(method)
    log_file = out / f"{method}.rank{os.environ.get('RANK', '0')}.log"

    def log(line):
        with open(log_file, "a") as f:
            f.write(line + "\n")

    cfg = TrainConfig(epochs=epochs, batch_size=batch, lr=3e-3, threads=1)
    try:
        summary = train(method, data, out / f"{method}.pt", cfg, model_config=config,
                        progress=False, log=log)
    finally:  # "exact" is this run's own method: it must not outlive it in the registry
        if method == "exact":
            methods.unregister("exact")
    if summary["rank"] == 0:
        (out / f"{method}.json").write_text(json.dumps(summary))
    return summary


if __name__ == "__main__":
    data, out, epochs, batch, *names = sys.argv[1:]
    for name in names:
        run(Path(data), Path(out), int(epochs), int(batch), name)
