"""Sand-shaped strokes: bounded kernel shapes, the smoothness-weighted broad-stroke prior, safe checkpoints."""

import math
import os
from dataclasses import replace

import numpy as np
import pytest
import skimage.data
import torch
from PIL import Image

from sandwarp.errors import SandwarpError
from sandwarp.fit.api import fit_image
from sandwarp.fit.checkpoint import CHECKPOINT_FORMAT, load_checkpoint, save_checkpoint
from sandwarp.fit.config import TopologyConfig, preset_config
from sandwarp.fit.engine import Fitter
from sandwarp.fit.init import SeedRegion, init_strokes
from sandwarp.fit.losses import background_loss, detail_smoothness, stroke_smoothness
from sandwarp.fit.params import ScaleBounds
from sandwarp.strokes import load_strokes
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE

BOUNDS = ScaleBounds(floor_px=0.4, max_aspect=4.0)


def assert_in_bounds(sigma, bounds=BOUNDS):
    sigma = np.asarray(sigma, dtype=np.float64)
    assert np.all(np.isfinite(sigma))
    assert sigma.min() >= bounds.floor_px
    assert np.max(sigma.max(axis=1) / sigma.min(axis=1)) <= bounds.max_aspect


def test_any_raw_parameters_give_a_sand_shaped_kernel():
    rng = np.random.default_rng(0)
    raw = np.concatenate([rng.normal(0, 3, (2000, 2)), rng.normal(0, 1e4, (2000, 2)),
                          [[np.inf, 0], [-np.inf, 0], [0, np.inf], [0, -np.inf], [1e30, 1e30], [-1e30, -1e30],
                           [30, -30], [-30, 30], [0, 0]]])
    sigma = BOUNDS.activate(torch.tensor(raw, dtype=torch.float32))
    assert sigma.dtype == torch.float32
    assert_in_bounds(sigma.numpy())


def test_create_projects_out_of_set_scales_and_inverts_inside_ones_exactly():
    outside = np.array([[0.01, 5.0], [100.0, 1.0], [1e-9, 1e-9], [0.3, 0.2], [2.0, 40.0]])
    assert_in_bounds(BOUNDS.activate(torch.tensor(BOUNDS.invert(outside))).numpy())
    # too elongated: the area σ_x·σ_y is kept at the largest aspect; too narrow: raised to the floor
    projected = BOUNDS.project(outside)
    assert projected[1, 0] * projected[1, 1] == pytest.approx(100.0)
    assert projected[1, 0] / projected[1, 1] == pytest.approx(math.exp(BOUNDS.log_aspect * math.tanh(3.0)))
    assert projected[2, 0] == projected[2, 1] == pytest.approx(BOUNDS.floor_px * 1.001 * (1 + math.exp(-4)))
    inside = np.array([[0.5, 0.45], [3.0, 1.0], [1.0, 3.9], [7.0, 7.0], [100.0, 30.0]])
    assert np.array_equal(BOUNDS.project(inside), inside)
    back = BOUNDS.activate(torch.tensor(BOUNDS.invert(inside), dtype=torch.float32)).numpy()
    assert np.allclose(back, inside, rtol=2e-6)


def test_scale_parameterisation_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    raw = torch.tensor(np.concatenate([rng.normal(0, 1, (6, 2)), [[2.5, -3.0], [-0.4, 4.0]]]), dtype=torch.float64,
                       requires_grad=True)
    assert torch.autograd.gradcheck(BOUNDS.activate, (raw,), eps=1e-6, atol=1e-7)


def test_steps_in_raw_parameters_move_sigma_as_log_sigma_steps_did():
    """λ is about log σ and r = log(σ_x/σ_y) about R·ρ away from the floor: unit Jacobians."""
    raw = torch.tensor([[0.0, math.log(5.0)]], dtype=torch.float64, requires_grad=True)
    jac = torch.autograd.functional.jacobian(lambda r: torch.log(BOUNDS.activate(r)), raw)[0, :, 0, :]
    assert jac[:, 1].numpy() == pytest.approx([0.92, 0.92], abs=0.08)  # d log σ / dλ (the floor takes a little)
    assert float(jac[0, 0] - jac[1, 0]) == pytest.approx(BOUNDS.log_aspect, rel=1e-6)  # d log(σx/σy) / dρ = R


def test_smoothness_is_one_on_a_flat_target_and_zero_on_a_textured_one():
    flat = np.full((96, 96, 3), 0.6, np.float32)
    shaded = np.repeat(np.linspace(0.3, 0.7, 96, dtype=np.float32)[None, :, None], 96, 0).repeat(3, 2)
    texture = np.repeat((np.random.default_rng(0).random((96, 96, 1)) > 0.5).astype(np.float32), 3, 2)
    args = (15 * 96 / 512, 12 * 96 / 512, 1e-3)
    assert detail_smoothness(flat, *args).min() == pytest.approx(1.0, abs=1e-6)
    assert detail_smoothness(shaded, *args)[10:-10, 10:-10].min() > 0.9
    assert detail_smoothness(texture, *args).max() < 1e-6
    # a stroke's weight is the mean under its points
    half = np.concatenate([flat[:, :48], texture[:, 48:]], axis=1)
    smooth = detail_smoothness(half, *args)
    w = stroke_smoothness(smooth, np.array([[5, 40], [20, 40], [80, 40], [90, 40], [5, 5], [90, 5]]), np.array([0, 2, 4, 6]))
    assert w[0] > 0.99 and w[1] < 0.01 and w[2] == pytest.approx(0.5 * (smooth[5, 5] + smooth[5, 90]))


def small_config(**kw):
    base = {"size": 96, "strokes": 60, "points": 8, "iterations": 120,
            "topology": TopologyConfig(every=30, freeze_last=30), "checkpoint_every": 60}
    return preset_config("preview", **{**base, **kw})


def test_background_prior_weight_follows_the_smoothness_under_each_stroke():
    target = np.full((64, 96, 3), 0.55, np.float32)
    target[:, 48:] = np.random.default_rng(0).random((64, 48, 3)) > 0.5  # detailed right half
    left, right = np.zeros((64, 96), bool), np.zeros((64, 96), bool)
    left[:, :16], right[:, 60:] = True, True  # a sweep's points lie within 12 px of its seed
    regions = [SeedRegion(left, 20, background=True, region=0), SeedRegion(right, 20, background=True, region=1)]
    f = Fitter(target, LIGHT_TABLE, ABSORPTION, small_config(), "cpu", regions)
    w = f.prior_weight.numpy()
    assert np.all(w[:20] > 0.9) and np.all(w[20:] < 0.1)
    # weight 0 switches the prior off entirely
    with torch.no_grad():
        assert float(background_loss(f.params, torch.zeros_like(f.prior_weight), 3.0, f.config)) == 0.0


def sweep_extent(means, scales, offsets):
    """(N,) (arc + 2σ_long) / (2σ_short) of each stroke, px / px."""
    out = []
    for i in range(len(offsets) - 1):
        pts = means[offsets[i]:offsets[i + 1]]
        arc = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
        out.append((arc + 2 * scales[i].max()) / (2 * scales[i].min()))
    return np.array(out)


def test_smooth_backdrop_seeds_long_horizontal_sweeps_and_the_prior_keeps_them():
    cfg = small_config(iterations=150, topology=TopologyConfig(every=30, freeze_last=30, reseed=False))
    target = np.repeat(np.linspace(0.35, 0.75, 64, dtype=np.float32)[:, None, None], 96, 1).repeat(3, 2)
    regions = [SeedRegion(np.ones((64, 96), bool), 30, background=True, region=0)]
    init = init_strokes(cfg, 64, 96, np.random.default_rng(0), regions, np.ones((64, 96), np.float32))
    assert np.all(init["angles"] == 0) and np.all(init["scales"][:, 0] > init["scales"][:, 1])
    assert np.all(sweep_extent(init["means"], init["scales"], init["offsets"]) >= cfg.sweep_ratio)
    f = Fitter(target, LIGHT_TABLE, ABSORPTION, cfg, "cpu", regions)
    for _ in range(cfg.iterations):
        f.step()
        if f.topology_due():
            f.apply_topology()
    h = f.params.host()
    assert np.mean(sweep_extent(h["means"], h["scales"], h["offsets"]) >= 0.95 * cfg.sweep_ratio) >= 0.9
    chords = np.diff(h["means"], axis=0)[np.diff(f.params.point_stroke.numpy()) == 0]
    assert np.median(np.abs(chords[:, 1]) / np.linalg.norm(chords, axis=1)) < 0.2  # curves stay horizontal
    width = h["scales"].min(axis=1)
    assert np.median(width) > 0.5 * cfg.background_radius_px * 96 / 512  # broad, not thinned to lines
    # the kernels line up along the curve instead of stacking where the spring would gather them
    stroke_of_chord = f.params.point_stroke.numpy()[:-1][np.diff(f.params.point_stroke.numpy()) == 0]
    spacing = np.linalg.norm(chords, axis=1) / h["scales"].max(axis=1)[stroke_of_chord]
    assert np.median(spacing) > 0.7 * cfg.init_spacing


def test_the_prior_spreads_a_bunched_sweep_along_its_curve():
    """Stacked points (as the spring energy gathers them) cost more than points init_spacing σ_long apart,
    and the gradient pushes the end points outward along the curve."""
    from sandwarp.fit.params import StrokeParams

    cfg = small_config()
    radius = 5.0
    sigma = np.array([[2 * radius, radius]])

    def params_with_spacing(spacing):
        means = np.stack([50 + spacing * np.arange(5), np.full(5, 40.0)], axis=1)
        return StrokeParams.create(means, np.zeros(5), sigma, [0.3], [0, 5], [True], [0], [0], 96.0, BOUNDS, "cpu")

    weight = torch.ones(1)
    stacked, spread = params_with_spacing(0.5), params_with_spacing(cfg.init_spacing * 2 * radius)
    loss = background_loss(stacked, weight, radius, cfg)
    at_rest = float(background_loss(spread, weight, radius, cfg).detach())
    assert at_rest < 1e-6  # a sweep of the prior's shape and spacing costs nothing
    assert float(loss.detach()) > 0.1
    loss.backward()
    assert stacked.means.grad[0, 0] > 0 > stacked.means.grad[-1, 0]


@pytest.mark.parametrize("flags", [{}, {"curve_guidance": False}, {"additive": True}])
def test_fitted_kernels_stay_inside_the_bounds(tmp_path, flags):
    path = tmp_path / "astronaut.png"
    Image.fromarray(skimage.data.astronaut()).save(path)
    cfg = replace(small_config(), **flags)
    result = fit_image(path, tmp_path / "out", cfg, "cpu", progress=False)
    assert result.summary["topology"]["passes"] == 2
    s = load_strokes(tmp_path / "out" / "strokes.npz")
    trickle = cfg.trickle_px * 96 / 512
    assert s.scales.min() >= trickle
    assert np.max(s.scales.max(axis=1) / s.scales.min(axis=1)) <= cfg.max_aspect
    assert result.summary["metrics"]["psnr"] > 16.0


class Payload:
    """Pickles to a call of os.system: what a crafted checkpoint would run on load."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_checkpoint_holding_a_pickled_object_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    torch.save({"format": CHECKPOINT_FORMAT, "target": "x", "leaves": Payload(marker)}, tmp_path / "checkpoint.pt")
    with pytest.raises(SandwarpError, match="refusing checkpoint.*posix.system"):
        load_checkpoint(tmp_path, "x")
    assert not marker.exists()
    # format 1 stored numpy arrays: refused by the safe loader, with the reason
    torch.save({"format": "sandwarp.checkpoint/1", "target": "x", "region": np.zeros(3)}, tmp_path / "checkpoint.pt")
    with pytest.raises(SandwarpError, match="older sandwarp"):
        load_checkpoint(tmp_path, "x")
    torch.save({"format": "sandwarp.checkpoint/1", "target": "x"}, tmp_path / "checkpoint.pt")
    with pytest.raises(SandwarpError, match="not a sandwarp.checkpoint/2 checkpoint"):
        load_checkpoint(tmp_path, "x")


def test_fitter_state_is_plain_data_and_round_trips(tmp_path):
    target = np.full((48, 64, 3), 0.5, np.float32)
    target[10:30, 20:40] = 0.2
    regions = [SeedRegion(np.ones((48, 64), bool), 20, background=True, region=0)]
    f = Fitter(target, LIGHT_TABLE, ABSORPTION, small_config(), "cpu", regions)
    for _ in range(5):
        f.step()
    save_checkpoint(tmp_path, f.state_dict(), "d")
    state = load_checkpoint(tmp_path, "d")
    g = Fitter(target, LIGHT_TABLE, ABSORPTION, small_config(), "cpu", regions)
    g.load_state_dict(state)
    assert np.array_equal(g.prior_weight.numpy(), f.prior_weight.numpy())
    assert np.array_equal(g.params.background, f.params.background) and g.params.region.dtype == np.int32
    for a, b in zip(f.params.leaves().values(), g.params.leaves().values()):
        assert torch.equal(a, b)
    f.step(), g.step()
    assert torch.equal(f.params.means, g.params.means)
