"""The fit on real photographs: quality, curve coherence, topology, checkpoints and resume."""

import json
from dataclasses import replace

import numpy as np
import pytest
import skimage.data
import torch
from PIL import Image

from sandwarp.errors import SandwarpError
from sandwarp.fit.api import fit_image
from sandwarp.fit.config import TopologyConfig, preset_config
from sandwarp.fit.engine import Fitter
from sandwarp.images import resize_long_side
from sandwarp.render import density_to_rgb, stroke_tensors
from sandwarp.splat import splat_density
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE, stylize
from sandwarp.strokes import load_strokes

SMALL = preset_config("preview", size=96, strokes=150, points=8, iterations=500,
                      topology=TopologyConfig(every=50, freeze_last=100), checkpoint_every=100)


def target_of(name, size=96):
    return stylize(resize_long_side(getattr(skimage.data, name)().astype(np.float32) / 255, size))


@pytest.mark.parametrize("name", ["chelsea", "coffee"])
def test_fit_reaches_quality_and_strokes_stay_strokes(tmp_path, name):
    path = tmp_path / f"{name}.png"
    Image.fromarray(getattr(skimage.data, name)()).save(path)
    result = fit_image(path, tmp_path / "out", SMALL, "cpu", progress=False)
    summary = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert summary["metrics"]["psnr"] >= 24.0, summary["metrics"]
    assert summary["coherent_fraction"] >= 0.9
    assert summary["topology"]["passes"] > 0
    strokes = load_strokes(tmp_path / "out" / "strokes.npz")
    assert strokes.n_strokes == summary["strokes"] and strokes.n_kernels == summary["kernels"]
    # the file alone re-renders the reconstruction (README, Files: another program can do it from the formula,
    # S = max(D − W, 0) with the wipes of ``kind``)
    png = np.asarray(Image.open(tmp_path / "out" / "reconstruction.png"), dtype=np.float32) / 255
    density = splat_density(*stroke_tensors(strokes, "cpu"), strokes.height, strokes.width,
                            kind=torch.as_tensor(strokes.kind))
    assert np.abs(density_to_rgb(density.numpy(), strokes) - png).max() <= 1 / 255 + 1e-6
    assert summary["wipes"]["strokes"] == strokes.n_wipes
    assert result.target.shape == (strokes.height, strokes.width, 3) and max(result.target.shape) == 96


def test_loss_decreases_and_topology_keeps_optimising():
    target = target_of("astronaut", 64)
    cfg = replace(SMALL, size=64, strokes=60, iterations=200, topology=TopologyConfig(every=40, freeze_last=40))
    f = Fitter(target, LIGHT_TABLE, ABSORPTION, cfg, "cpu")
    losses = []
    for _ in range(cfg.iterations):
        losses.append(float(f.step()))
        if f.topology_due():
            f.apply_topology()
    assert f.stats.topology_passes == 3
    assert np.mean(losses[-10:]) < 0.3 * np.mean(losses[:10])


def interrupt_at(monkeypatch, call):
    """Make the ``call``-th Fitter.step raise KeyboardInterrupt (as Ctrl-C would)."""
    calls = {"n": 0}
    real_step = Fitter.step

    def step(self):
        calls["n"] += 1
        if calls["n"] == call:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(Fitter, "step", step)


def test_resume_after_interrupt_continues_the_same_fit(tmp_path, monkeypatch):
    path = tmp_path / "coins.png"
    Image.fromarray(skimage.data.coins()).save(path)
    cfg = replace(SMALL, size=48, strokes=40, iterations=80, topology=TopologyConfig(every=20, freeze_last=20),
                  checkpoint_every=30)
    straight = fit_image(path, tmp_path / "a", cfg, "cpu", progress=False)
    with monkeypatch.context() as m:
        interrupt_at(m, 41)
        with pytest.raises(KeyboardInterrupt):
            fit_image(path, tmp_path / "b", cfg, "cpu", progress=False)
    assert not (tmp_path / "b" / "strokes.npz").exists()
    with pytest.raises(SandwarpError, match="other fit options"):
        fit_image(path, tmp_path / "b", replace(cfg, strokes=41), "cpu", resume=True, progress=False)
    resumed = fit_image(path, tmp_path / "b", cfg, "cpu", resume=True, progress=False)
    assert resumed.summary["timings"]["iterations"] == 40
    assert straight.strokes.n_kernels == resumed.strokes.n_kernels
    assert np.allclose(straight.strokes.means, resumed.strokes.means, atol=1e-3)
    assert np.allclose(straight.strokes.opacity, resumed.strokes.opacity, atol=1e-4)


def test_resume_without_checkpoint_is_refused(tmp_path):
    path = tmp_path / "camera.png"
    Image.fromarray(skimage.data.camera()).save(path)
    with pytest.raises(SandwarpError, match="no checkpoint"):
        fit_image(path, tmp_path / "none", replace(SMALL, size=32, iterations=5), "cpu", resume=True, progress=False)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_graph_iterations_match_eager_ones():
    """Two fitters in a row, with topology passes (recaptures) and a pair-list poll, graph vs eager."""
    target = target_of("astronaut", 96)
    cfg = replace(SMALL, strokes=120, iterations=70, topology=TopologyConfig(every=20, freeze_last=10))
    results = []
    for graph in (True, False, True):
        f = Fitter(target, LIGHT_TABLE, ABSORPTION, replace(cfg, cuda_graph=graph), "cuda:0")
        for _ in range(cfg.iterations):
            f.step()
            if f.topology_due():
                f.apply_topology()
        torch.cuda.synchronize()
        assert f.stats.cuda_graph_error is None
        assert (f.stats.cuda_graph_captures > 0) == graph
        results.append(f.params.means_px().detach().cpu())
    assert results[0].shape == results[1].shape == results[2].shape
    assert torch.allclose(results[0], results[1], atol=0.05)
    assert torch.allclose(results[0], results[2], atol=0.05)
