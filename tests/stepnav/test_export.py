"""Exported graphs compute what the PyTorch networks compute (onnxruntime on the CPU)."""

import json

import numpy as np
import pytest
import torch

from stepnav import checkpoint, methods
from stepnav.config import to_dict
from stepnav.export import export, graphs, load_model
from stepnav.nets.normalisation import Normalisation
from tiny_methods import tiny_config


def write_checkpoint(path, name):
    cfg = tiny_config(name)
    norm = Normalisation((1.3, 0.6))
    torch.manual_seed(0)
    model = methods.get(name).build_model(cfg, norm)
    with torch.no_grad():
        for p in model.parameters():  # zero-initialised output layers would hide mistakes
            p.add_(0.05 * torch.randn_like(p))
    checkpoint.save(path, {"method": name, "config": to_dict(cfg),
                           "normalisation": to_dict(norm), "model": model.state_dict()})
    return path


def random_inputs(example, rng):
    out = []
    for x in example:
        if x.ndim == 4:  # a camera frame, 0..255
            out.append(torch.randint(0, 256, x.shape).float())
        elif x.ndim == 1 and x.shape == (1,):
            out.append(torch.tensor([float(rng.uniform(0.05, 0.95))]))
        else:
            out.append(torch.as_tensor(rng.normal(size=tuple(x.shape)), dtype=torch.float32))
    return out


def reference(model, name, inputs):
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with torch.no_grad():
            out = graphs(model)[name][0].eval()(*inputs)
    finally:
        torch.backends.mha.set_fastpath_enabled(True)
    return [o.numpy() for o in (out if isinstance(out, tuple) else (out,))]


@pytest.mark.parametrize("name", ["stepnav", "nomad", "vint"])
def test_onnx_graphs_match_pytorch(name, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    ck = write_checkpoint(tmp_path / "ck.pt", name)
    manifest = export(ck, "onnx", tmp_path / "out")
    assert json.loads((tmp_path / "out" / "manifest.json").read_text()) == manifest
    model, _ = load_model(ck)
    expected = {"encoder", "context", "head" if name == "vint" else "velocity"}
    assert set(manifest["graphs"]) == expected
    rng = np.random.default_rng(1)
    for gname, (_, example, in_names, out_names) in graphs(model).items():
        session = ort.InferenceSession(str(tmp_path / "out" / manifest["graphs"][gname]["file"]),
                                       providers=["CPUExecutionProvider"])
        assert [i.name for i in session.get_inputs()] == in_names
        assert [o.name for o in session.get_outputs()] == out_names
        for trial in range(3):
            inputs = random_inputs(example, rng)
            if gname == "context":  # flags are 0/1; try every combination that has a goal
                inputs[1] = torch.tensor([float(trial != 1)])
                inputs[2] = torch.tensor([float(trial != 2)])
            got = session.run(None, {n: x.numpy() for n, x in zip(in_names, inputs)})
            for a, b in zip(got, reference(model, gname, inputs)):
                assert a.shape == b.shape
                np.testing.assert_allclose(a, b, atol=1e-4, rtol=0)


def test_torchscript_graphs_match_pytorch(tmp_path):
    ck = write_checkpoint(tmp_path / "ck.pt", "stepnav")
    manifest = export(ck, "torchscript", tmp_path / "ts")
    model, _ = load_model(ck)
    rng = np.random.default_rng(2)
    for gname, (_, example, _, _) in graphs(model).items():
        scripted = torch.jit.load(str(tmp_path / "ts" / manifest["graphs"][gname]["file"]))
        inputs = random_inputs(example, rng)
        with torch.no_grad():
            got = scripted(*inputs)
        got = got if isinstance(got, tuple) else (got,)
        for a, b in zip(got, reference(model, gname, inputs)):
            np.testing.assert_allclose(a.numpy(), b, atol=1e-4, rtol=0)


def test_export_refuses_a_bad_format_and_a_missing_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="format"):
        export(tmp_path / "x.pt", "tflite", tmp_path / "out")
    with pytest.raises(FileNotFoundError):
        export(tmp_path / "missing.pt", "onnx", tmp_path / "out")


def test_the_encoder_graph_scales_frames_as_the_policy_does(tmp_path):
    from stepnav.frame_cache import FrameEncoder

    model, _ = load_model(write_checkpoint(tmp_path / "ck.pt", "stepnav"))
    size = model.cfg.encoder.image_size
    frame = np.random.default_rng(3).integers(0, 256, (size, size, 3), dtype=np.uint8)
    with torch.no_grad():
        graph = graphs(model)["encoder"][0](torch.as_tensor(frame[None]).float())
        policy_side = FrameEncoder(model.encoder, size, torch.device("cpu"))._encode((frame,))
    np.testing.assert_allclose(graph[0].numpy(), policy_side.numpy(), atol=1e-6, rtol=0)
