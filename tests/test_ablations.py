"""The ablation switches of ``sandwarp fit`` mean what they are documented to mean (CPU, tiny fits).

Configurations come from the CLI's own flag mapping (``fit_config_from_options``), so these
tests check the switches as a user sets them.
"""

from dataclasses import replace

import numpy as np
import pytest
import skimage.data
import torch
from PIL import Image
from test_topology import line, strokes_from

from sandwarp.cli.options import fit_config_from_options
from sandwarp.fit.api import fit_image, prepare_target, seed_regions
from sandwarp.fit.engine import Fitter
from sandwarp.fit.losses import geometry_loss
from sandwarp.fit.topology import apply_topology
from sandwarp.images import resize_long_side
from sandwarp.plan import make_plan
from sandwarp.render import render_density
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE, stylize

SIZE, STROKES, POINTS, ITERATIONS = 64, 40, 12, 60
NO_FLAGS = {"no_curve_guidance": False, "additive": False, "no_stroke_merge": False, "no_stroke_split": False}


def config(**flags):
    """The CLI's mapping of the ablation flags on a tiny preview fit (topology every 5 iterations)."""
    cfg = fit_config_from_options("preview", ITERATIONS, STROKES, POINTS, SIZE, None, **{**NO_FLAGS, **flags})
    return replace(cfg, topology=replace(cfg.topology, every=5, freeze_last=10), checkpoint_every=ITERATIONS)


def target(name="chelsea"):
    return stylize(resize_long_side(getattr(skimage.data, name)().astype(np.float32) / 255, SIZE))


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    path = tmp_path_factory.mktemp("ablation") / "chelsea.png"
    Image.fromarray(skimage.data.chelsea()).save(path)
    return path


@pytest.fixture(scope="module")
def fits(photo, tmp_path_factory):
    """Summaries and strokes of the full method and each ablation on the same photograph."""
    out = tmp_path_factory.mktemp("fits")
    runs = {"full": (config(), "auto"), "SM": (config(no_stroke_merge=True), "auto"),
            "SS": (config(no_stroke_split=True), "auto"), "CG": (config(no_curve_guidance=True), "auto"),
            "SP": (config(), None), "SR": (config(additive=True), "auto")}
    return {name: fit_image(photo, out / name, cfg, "cpu", plan=plan, progress=False)
            for name, (cfg, plan) in runs.items()}


def fitter_after(cfg, steps=15):
    f = Fitter(target(), LIGHT_TABLE, ABSORPTION, cfg, "cpu")
    for _ in range(steps):
        f.step()
    return f


def test_cg_every_stroke_one_point_and_loss_is_reconstruction_only():
    guided, free = fitter_after(config()), fitter_after(config(no_curve_guidance=True))
    lengths = np.diff(free.params.offsets.cpu().numpy())
    assert np.all(lengths == 1) and free.params.n_strokes == STROKES * POINTS
    # every kernel has its own scale and opacity: one row per kernel
    assert free.params.log_scales.shape[0] == free.params.opacity_logits.shape[0] == free.params.n_points
    with torch.no_grad():
        total, rec = free.loss()
        assert float(total) == float(rec)
        assert float(geometry_loss(free.params, free.config)) == 0.0
        g_total, g_rec = guided.loss()
        assert float(g_total - g_rec) > 0.0  # the guided fit does pay for spring and smoothness
    assert not free.config.topology.merge and not free.config.topology.split


def test_cg_fit_keeps_one_point_strokes_without_merge_or_split(fits):
    s, summary = fits["CG"].strokes, fits["CG"].summary
    assert np.all(s.counts == 1) and summary["strokes"] == summary["kernels"]
    assert summary["topology"]["strokes_merged"] == 0 and summary["topology"]["splits"] == 0
    # the one-point strokes remember the initial curve they came from
    assert len(np.unique(fits["CG"].curve)) <= STROKES and len(fits["CG"].curve) == s.n_strokes


def test_sr_rendering_is_additive_on_black():
    sub, add = Fitter(target(), LIGHT_TABLE, ABSORPTION, config(), "cpu"), \
        Fitter(target(), LIGHT_TABLE, ABSORPTION, config(additive=True), "cpu")
    images = {}
    with torch.no_grad():
        for name, f in (("sub", sub), ("add", add)):
            for logit in (-30.0, -2.0, 0.0):
                f.params.opacity_logits.fill_(logit)
                images[name, logit] = f.render()[1].numpy()
    # empty canvas: black for SR, the light table for subtractive rendering
    assert images["add", -30.0].max() < 1e-4
    assert np.allclose(images["sub", -30.0], LIGHT_TABLE.reshape(1, 1, 3), atol=1e-4)
    # more sand: brighter everywhere with SR, darker everywhere with absorption
    assert np.all(images["add", 0.0] >= images["add", -2.0] - 1e-6)
    assert images["add", 0.0].mean() > images["add", -2.0].mean() + 0.01
    assert np.all(images["sub", 0.0] <= images["sub", -2.0] + 1e-6)
    assert images["sub", 0.0].mean() < images["sub", -2.0].mean() - 0.01


def test_sr_fit_reconstruction_is_additive(fits):
    full, sr = fits["full"], fits["SR"]
    assert sr.summary["config"]["additive"] and not full.summary["config"]["additive"]
    for result, sand_brightens in ((sr, True), (full, False)):
        density = render_density(result.strokes, "cpu")
        luminance = result.reconstruction.mean(axis=2)
        dense = luminance[density >= np.quantile(density, 0.9)].mean()
        sparse = luminance[density <= np.quantile(density, 0.1)].mean()
        assert (dense > sparse) == sand_brightens, (dense, sparse)


def must_split_and_merge():
    """Host strokes a topology pass must change: one with a 27 px gap (split at 2σ = 4 px) and two
    that run on end to end 3 px apart (merged)."""
    return strokes_from([line(0, 0, 1, 0, 4) + line(30, 0, 1, 0, 3), line(0, 20, 1, 0, 4), line(6, 20, 1, 0, 4)])


def test_sm_no_strokes_merged_while_full_merges(fits):
    topology = {name: config(**flags).topology for name, flags in (("full", {}), ("SM", {"no_stroke_merge": True}))}
    full = apply_topology(must_split_and_merge(), topology["full"], late=False)[3]
    sm = apply_topology(must_split_and_merge(), topology["SM"], late=False)[3]
    assert full.strokes_merged > 0 and sm.strokes_merged == 0 and sm.splits > 0  # only merging is off
    assert fits["SM"].summary["topology"]["strokes_merged"] == 0
    assert fits["SM"].summary["config"]["topology"]["merge"] is False


def test_ss_no_splits_while_full_splits(fits):
    full = apply_topology(must_split_and_merge(), config().topology, late=False)[3]
    ss = apply_topology(must_split_and_merge(), config(no_stroke_split=True).topology, late=False)[3]
    assert full.splits > 0 and ss.splits == 0 and ss.strokes_merged > 0  # only splitting is off
    assert fits["SS"].summary["topology"]["splits"] == 0
    assert fits["SS"].summary["config"]["topology"]["split"] is False
    assert fits["SS"].summary["config"]["topology"]["merge"] is True


def test_sp_no_regions_and_no_background_terms(fits, photo):
    sp, full = fits["SP"], fits["full"]
    assert np.all(sp.strokes.region == -1) and sp.summary["plan"] is None
    assert not sp.strokes.meta["planned"]
    assert np.any(full.strokes.region >= 0) and full.summary["plan"] is not None
    # without a plan no stroke is under the background terms: the loss is reconstruction + geometry
    photo_rgb, tgt = prepare_target(photo, SIZE)
    planned = seed_regions(make_plan(photo_rgb), photo_rgb, STROKES)
    for regions, background_terms in ((None, False), (planned, True)):
        f = Fitter(tgt, LIGHT_TABLE, ABSORPTION, config(), "cpu", regions=regions)
        assert f.params.background.any() == background_terms
        with torch.no_grad():
            total, rec = f.loss()
            rest = float(total - rec - geometry_loss(f.params, f.config))
        assert (rest > 1e-6) == background_terms, rest
