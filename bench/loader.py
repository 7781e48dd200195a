"""A training sample's loading, with the compiled kernels against the code they replaced.

    python -m bench.loader --data runs/stepnav-sim/data [--checkpoint checkpoints/stepnav-sim.pt]
        [--samples 200] [--rounds 3] [--json]

Times ``TrajectoryDataset.__getitem__`` for the model config of ``--checkpoint`` (its label
target, visibility and priors) on ``--samples`` samples spread over the train split, two ways:
``compiled``, as training runs now, and ``reference``, the visibility rays in numpy and the
success field's searches in scipy (``visibility.visible_cells_reference``, and the scipy branch
of ``prior.shortest_tree`` under ``SuccessField.distances``), as they ran before the kernel took
them; the prior's searches are compiled in both. Each sample's priors are extracted anew on
every load (a first epoch's work: the dataset keeps them after). Interleaved, one thread: each
round loads every sample once each way, the samples in an order shuffled anew per round and
each sample's two loads back to back in a random order. Reports each way's median and p95 per
sample and the reference's time over the compiled per round (its total), median and
quartiles; checks both give the same arrays. The load average is taken at the start and the
end. ``--json`` prints one JSON object last.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from contextlib import contextmanager
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from bench.machine import describe  # noqa: E402

WAYS = ("compiled", "reference")


@contextmanager
def reference_labels():
    """The visibility and the success field's searches as they ran before the kernel took them
    (the prior's searches stay compiled)."""
    from stepnav.planning import prior, success_field, visibility
    from stepnav.training import data

    def scipy_tree(*args, **kw):  # the success field's searches alone on scipy
        prior.use_compiled = False
        try:
            return prior.shortest_tree(*args, **kw)
        finally:
            prior.use_compiled = True

    saved = data.visible_cells, success_field.shortest_tree
    data.visible_cells, success_field.shortest_tree = visibility.visible_cells_reference, scipy_tree
    try:
        yield
    finally:
        data.visible_cells, success_field.shortest_tree = saved


def load_ms(ds, i: int, way: str) -> tuple[float, dict]:
    ds._prior_cache.pop(i, None)  # the first epoch's work: priors extracted, not remembered
    t0 = time.perf_counter()
    if way == "reference":
        with reference_labels():
            sample = ds[i]
    else:
        sample = ds[i]
    return (time.perf_counter() - t0) * 1e3, sample


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k]))
                                        for k in a)


def interleave(ds, indices, rounds: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    times = {w: [] for w in WAYS}
    totals = {w: [] for w in WAYS}
    agree = True
    for _ in range(rounds):
        total = dict.fromkeys(WAYS, 0.0)
        for i in rng.permutation(indices):
            got = {}
            for way in rng.permutation(WAYS):
                ms, got[way] = load_ms(ds, int(i), str(way))
                times[way].append(ms)
                total[way] += ms
            agree &= same(got["compiled"], got["reference"])
        for w in WAYS:
            totals[w].append(total[w])
    return {"times": times, "totals": totals, "same": bool(agree)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.loader", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="a dataset folder (stepnav collect's)")
    ap.add_argument("--checkpoint", default="checkpoints/stepnav-sim.pt",
                    help="the StepNav checkpoint whose model config sets the labels")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    args = ap.parse_args(argv)
    if args.samples < 1 or args.rounds < 1:
        ap.error("--samples and --rounds must be >= 1")
    if not Path(args.checkpoint).is_file():
        ap.error(f"--checkpoint: no such file {args.checkpoint!r}")
    if not (Path(args.data) / "data_splits").is_dir():
        ap.error(f"--data must be a dataset folder with data_splits/, got {args.data!r}")

    import torch

    from stepnav import checkpoint, methods
    from stepnav.config import from_dict
    from stepnav.planning import prior
    from stepnav.training.data import TrajectoryDataset
    from stepnav.training.train import data_config_for

    if not prior.compiled():
        ap.error("the compiled kernel is not built (pip install -e . builds it)")
    torch.set_num_threads(1)
    state = checkpoint.load(args.checkpoint)
    spec = methods.get(state["method"])
    dcfg = data_config_for(from_dict(spec.config_cls, state["config"]))
    ds = TrajectoryDataset(args.data, "train", dcfg)
    if len(ds) == 0:
        ap.error(f"--data {args.data!r} has no training samples")
    indices = np.unique(np.linspace(0, len(ds) - 1, min(args.samples, len(ds))).astype(int))
    load_start = os.getloadavg()
    run = interleave(ds, indices, args.rounds)
    load_end = os.getloadavg()
    ratios = np.array(run["totals"]["reference"]) / np.array(run["totals"]["compiled"])
    report = {
        "machine": describe(), "load_average": [load_start, load_end], "data": str(args.data),
        "samples": int(len(indices)), "rounds": args.rounds, "same_samples": run["same"],
        "rows": {w: {"median_ms": float(np.median(run["times"][w])),
                     "p95_ms": float(np.percentile(run["times"][w], 95))} for w in WAYS},
        "ratio_reference_over_compiled": {"median": float(np.median(ratios)),
                                          "quartiles": [float(q) for q in
                                                        np.percentile(ratios, [25, 75])]}}
    (a1, _, _), (b1, _, _) = report["load_average"]
    print(f"Machine: {report['machine']}; one thread; load average {a1:.2f} at the start, "
          f"{b1:.2f} at the end; {report['samples']} samples x {args.rounds} rounds")
    for w in WAYS:
        r = report["rows"][w]
        print(f"  {w:9s}  median {r['median_ms']:.2f} ms  p95 {r['p95_ms']:.2f} ms a sample")
    q = report["ratio_reference_over_compiled"]
    print(f"  reference / compiled per round: {q['median']:.2f} [{q['quartiles'][0]:.2f}, "
          f"{q['quartiles'][1]:.2f}]; the same samples: {run['same']}")
    if args.json:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
