"""Wipe strokes (issue 18): the splat S = max(D − W, 0) and its adjoint, the strokes format v2, the
topology by kind, the wipe budget and seeding, a fit where wipes pay, and the CLI switches."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from cli_helpers import run_cli
from PIL import Image
from test_splat import as_tensors, assert_matches_finite_differences, random_strokes
from test_topology import line, strokes_from

from sandwarp.errors import SandwarpError
from sandwarp.fit.config import TopologyConfig, preset_config
from sandwarp.fit.engine import Fitter
from sandwarp.fit.init import SeedRegion
from sandwarp.fit.topology import apply_topology, merge_strokes, prune, split_strokes
from sandwarp.fit.wipes import find_marks, mark_depth, share_regions
from sandwarp.reference import splat_density_reference
from sandwarp.splat import PairCapacity, splat_density
from sandwarp.strokes import STROKES_FORMAT, Strokes, load_strokes, save_strokes
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE, density_colour

H, W = 37, 45


def random_kinds(rng, n, share=0.4):
    kind = (rng.random(n) < share).astype(np.int8)
    kind[0], kind[1] = 0, 1  # both kinds present
    return kind


def wipe_reference(means, angles, scales, opacity, offsets, kind, height, width):
    """max(D − W, 0) from the dense reference of each kind (opacity masked to the kind)."""
    wipe = torch.as_tensor(kind != 0, device=opacity.device)
    d = splat_density_reference(means, angles, scales, opacity * ~wipe, offsets, height, width)
    w = splat_density_reference(means, angles, scales, opacity * wipe, offsets, height, width)
    return torch.relu(d - w), d, w


def wiping_strokes(rng, n=14):
    """Random strokes of both kinds, the wipes' opacity 0.6× the deposits' draw, so that both D > W
    and D < W occur over large parts of the image."""
    arrays = list(random_strokes(rng, n, H, W, scale=(1.5, 6.0)))
    kind = random_kinds(rng, n)
    arrays[3] = np.where(kind == 1, 0.6 * arrays[3], arrays[3])
    return tuple(arrays), kind


def test_forward_matches_dense_reference_and_clamps(device, rng):
    arrays, kind = wiping_strokes(rng)
    ours = splat_density(*as_tensors(arrays, device), H, W, kind=torch.tensor(kind, device=device)).cpu().double()
    ref, d, w = wipe_reference(*as_tensors(arrays, "cpu", torch.float64), kind, H, W)
    assert (d - w < -0.05).float().mean() > 0.05 and (d - w > 0.05).float().mean() > 0.2  # both sides of the clamp
    assert torch.allclose(ours, ref, atol=2e-5)
    assert float(ours.min()) == 0.0


def test_gradients_match_dense_reference(device, rng):
    arrays, kind = wiping_strokes(rng)
    weights = torch.tensor(rng.standard_normal((H, W)))
    ours = as_tensors(arrays, device, grad=True)
    (splat_density(*ours, H, W, kind=torch.tensor(kind, device=device)) * weights.to(device).float()).sum().backward()
    ref = as_tensors(arrays, "cpu", torch.float64, grad=True)
    (wipe_reference(*ref, kind, H, W)[0] * weights).sum().backward()
    for name, a, b in zip(("means", "angles", "scales", "opacity"), ours[:4], ref[:4]):
        scale = b.grad.abs().max().item()
        assert scale > 0, name
        err = (a.grad.cpu().double() - b.grad).abs().max().item()
        assert err <= 2e-4 * scale + 1e-5, f"{name}: {err} vs {scale}"
    wipe_points = torch.as_tensor(np.repeat(kind, np.diff(arrays[4])) == 1)
    assert ref[0].grad[wipe_points].abs().max() > 0  # wipes do receive gradients


def test_gradients_match_finite_differences(device, rng):
    arrays, kind = wiping_strokes(rng, n=8)
    weights = torch.tensor(rng.standard_normal((H, W)), dtype=torch.float64)
    ours = as_tensors(arrays, device, grad=True)
    (splat_density(*ours, H, W, kind=torch.tensor(kind, device=device)) * weights.to(device).float()).sum().backward()

    def loss(t):
        with torch.no_grad():
            return float((wipe_reference(*t, kind, H, W)[0] * weights).sum())

    assert_matches_finite_differences(ours, as_tensors(arrays, "cpu", torch.float64), loss, rng)


def test_without_wipes_the_result_is_the_deposit_only_one(device, rng):
    """kind None (the deposit-only path) and kind all zeros give the same bits, forward and
    backward, and a wipe far from every deposit changes nothing where the deposits are."""
    arrays = random_strokes(rng, 10, H, W)
    weights = torch.tensor(rng.standard_normal((H, W)), dtype=torch.float32, device=device)
    results = []
    for kind in (None, torch.zeros(10, dtype=torch.int8, device=device)):
        leaves = as_tensors(arrays, device, grad=True)
        density = splat_density(*leaves, H, W, capacity=PairCapacity(), kind=kind)
        (density * weights).sum().backward()
        results.append([density.detach()] + [t.grad for t in leaves[:4]])
    for a, b in zip(*results):
        assert torch.equal(a, b)
    ref = splat_density_reference(*as_tensors(arrays, "cpu", torch.float64), H, W)
    assert torch.allclose(results[0][0].cpu().double(), ref, atol=2e-5)
    # one more stroke, a wipe, on a canvas twice as wide, beyond every deposit's reach
    means, angles, scales, opacity, offsets = as_tensors(arrays, device)
    far = torch.tensor([[2 * W - 3.0, H / 2]], device=device)
    wide = splat_density(torch.cat([means, far]), torch.cat([angles, angles[:1]]),
                         torch.cat([scales, torch.tensor([[2.0, 2.0]], device=device)]),
                         torch.cat([opacity, opacity[:1]]),
                         torch.cat([offsets, offsets[-1:] + 1]), H, 2 * W,
                         kind=torch.tensor([0] * 10 + [1], device=device))
    alone = splat_density(means, angles, scales, opacity, offsets, H, 2 * W)
    assert torch.equal(wide[:, : W + 8], alone[:, : W + 8])


def test_a_wipe_removes_at_most_the_sand_there(device):
    """A wipe over a deposit takes its density away; a wipe on bare table leaves bare table."""
    means = torch.tensor([[16.5, 16.5], [16.5, 16.5], [48.5, 16.5]], device=device)
    one = torch.ones(3, device=device)
    s = splat_density(means, 0 * one, torch.full((3, 2), 3.0, device=device),
                      torch.tensor([0.8, 0.3, 0.9], device=device), torch.arange(4, dtype=torch.int32, device=device),
                      32, 64, kind=torch.tensor([0, 1, 1], device=device)).cpu()
    assert abs(float(s[16, 16]) - 0.5) < 1e-5
    assert float(s[:, 40:].abs().max()) == 0.0


# -- the strokes file ------------------------------------------------------------------------

def tiny_strokes(kind=None):
    curves = [[[3, 4], [6, 4]], [[10, 10]], [[20, 5], [22, 6]]]
    return Strokes.from_curves(curves, (2.0, 2.0), [0.5, 0.4, 0.3], 20, 30, absorption=np.full(3, 0.8),
                               order=[2, 0, 1], meta={"a": 1}, kind=kind)


def test_strokes_default_to_deposits_and_round_trip_version_2(tmp_path):
    assert np.array_equal(tiny_strokes().kind, [0, 0, 0]) and tiny_strokes().kind.dtype == np.int8
    s = tiny_strokes(np.array([0, 1, 0], np.int8))
    assert s.n_wipes == 1 and np.array_equal(s.with_order(np.array([0, 1, 2])).kind, s.kind)
    save_strokes(tmp_path / "s.npz", s)
    data = np.load(tmp_path / "s.npz")
    assert str(data["format"]) == STROKES_FORMAT == "sandwarp.strokes/2" and data["kind"].dtype == np.int8
    back = load_strokes(tmp_path / "s.npz")
    assert np.array_equal(back.kind, [0, 1, 0]) and back.kind.dtype == np.int8
    assert np.array_equal(back.order, s.order) and back.meta == s.meta


def test_version_1_reads_as_deposits_and_other_versions_are_refused(tmp_path):
    save_strokes(tmp_path / "s.npz", tiny_strokes(np.array([1, 1, 0], np.int8)))
    data = dict(np.load(tmp_path / "s.npz"))
    v1 = {k: v for k, v in data.items() if k != "kind"}
    np.savez(tmp_path / "v1.npz", **{**v1, "format": np.array("sandwarp.strokes/1")})
    old = load_strokes(tmp_path / "v1.npz")
    assert np.array_equal(old.kind, [0, 0, 0]) and np.array_equal(old.means, data["means"])
    np.savez(tmp_path / "v3.npz", **{**data, "format": np.array("sandwarp.strokes/3")})
    np.savez(tmp_path / "nokind.npz", **v1)
    np.savez(tmp_path / "badkind.npz", **{**data, "kind": np.array([0, 2, 1], np.int8)})
    np.savez(tmp_path / "floatkind.npz", **{**data, "kind": np.array([0.0, 1.0, 0.0])})
    np.savez(tmp_path / "shortkind.npz", **{**data, "kind": np.array([0, 1], np.int8)})
    np.savez(tmp_path / "widekind.npz", **{**data, "kind": np.array([0, 257, 1], np.int64)})
    for name, match in (("v3", "sandwarp.strokes/3"), ("nokind", "must hold kind"), ("badkind", "kind must hold"),
                        ("floatkind", "kind has dtype"), ("shortkind", "kind has shape"),
                        ("widekind", "kind must hold")):
        with pytest.raises(SandwarpError, match=match):
            load_strokes(tmp_path / f"{name}.npz")
    with pytest.raises(SandwarpError, match="kind must hold"):
        save_strokes(tmp_path / "x.npz", tiny_strokes(np.array([0, 3, 0], np.int8)))


# -- topology --------------------------------------------------------------------------------

def with_kind(s, kind):
    s.kind = np.asarray(kind, np.int8)
    return s


def test_prune_and_split_keep_kinds():
    s = with_kind(strokes_from([line(0, 0, 1, 0, 3), line(0, 5, 1, 0, 3), line(0, 9, 1, 0, 3) + line(40, 9, 1, 0, 3)]),
                  [1, 0, 1])
    s.opacity[0] = 0.001
    out, _, stroke_src, n = prune(s, 0.01, 3.0)
    assert n == 1 and list(out.kind) == [0, 1]
    out, _, stroke_src, n = split_strokes(out, 2.0)
    assert n == 1 and list(out.kind) == [0, 1, 1] and list(stroke_src) == [0, 1, 1]


def test_a_wipe_merges_only_with_a_wipe():
    cfg = TopologyConfig()
    a, b = line(0, 0, 1, 0, 5), line(12, 0, -1, 0, 5)  # meet head to tail (see test_topology)
    for kinds, merged in (([0, 0], 1), ([1, 1], 1), ([0, 1], 0), ([1, 0], 0)):
        out, _, _, n = merge_strokes(with_kind(strokes_from([a, b]), kinds), cfg)
        assert n == merged, kinds
        assert list(out.kind) == (kinds[:1] if merged else kinds)
    s = with_kind(strokes_from([a, b, line(0, 20, 1, 0, 4) + line(40, 20, 1, 0, 4)]), [1, 1, 0])
    out, _, stroke_src, report = apply_topology(s, cfg, late=False)
    assert report.strokes_merged == 1 and report.splits == 1 and list(out.kind) == [1, 0, 0]
    assert np.array_equal(out.kind, s.kind[stroke_src])


# -- the wipe budget and the fit -------------------------------------------------------------

def dots_on_dark(size=64, n=12, seed=0, light_on_dark=True):
    """A dark field with n light dots (or its negative: dark dots on light)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    density = np.full((size, size), 1.0, np.float32)
    for x, y in rng.uniform(6, size - 6, (n, 2)):
        density -= 0.85 * np.exp(-0.5 * ((xx - x) ** 2 + (yy - y) ** 2) / 1.2 ** 2)
    density = np.clip(density, 0, 1)
    if not light_on_dark:
        density = 1.0 - density
    return density_colour(density, LIGHT_TABLE, ABSORPTION)


SMALL = preset_config("preview", size=64, strokes=60, points=8, iterations=200,
                      topology=TopologyConfig(every=20, freeze_last=40))


def test_marks_are_light_things_in_sand_and_nothing_else():
    light = find_marks(SMALL, dots_on_dark(), LIGHT_TABLE, ABSORPTION)
    assert 6 <= light.budget <= int(SMALL.wipe_max_fraction * SMALL.strokes)
    assert find_marks(SMALL, dots_on_dark(light_on_dark=False), LIGHT_TABLE, ABSORPTION).budget == 0
    flat = np.tile(LIGHT_TABLE, (64, 64, 1)).astype(np.float32)
    assert find_marks(SMALL, flat, LIGHT_TABLE, ABSORPTION).budget == 0
    assert find_marks(replace(SMALL, wipes=0), dots_on_dark(), LIGHT_TABLE, ABSORPTION).budget == 0
    asked = find_marks(replace(SMALL, wipes=20), dots_on_dark(), LIGHT_TABLE, ABSORPTION)
    assert asked.budget == 20 and not asked.automatic
    # a plan's regions give the wipes their share of the strokes
    mask = np.ones((4, 4), bool)
    regions = [SeedRegion(mask, 31), SeedRegion(mask, 10), SeedRegion(mask, 1)]
    assert [r.count for r in share_regions(regions, 21)] == [16, 5, 0]
    assert share_regions(regions, 42) is regions
    # a broad light area is no mark: deposits just leave it bare
    density = np.full((64, 64), 0.9, np.float32)
    density[:, 32:] = 0.0
    assert mark_depth(density, 6.0)[0][:, 36:].max() == 0.0


def fitted(target, cfg):
    f = Fitter(target, LIGHT_TABLE, ABSORPTION, cfg, "cpu")
    for _ in range(cfg.iterations):
        f.step()
        if f.topology_due():
            f.apply_topology()
    with torch.no_grad():
        image = f.render()[1].numpy()
    return f, -10 * np.log10(np.mean((image - target) ** 2))


def test_wipes_beat_deposits_alone_on_light_marks_at_the_same_stroke_count():
    target = dots_on_dark()
    with_wipes, psnr_wipes = fitted(target, SMALL)
    without, psnr_none = fitted(target, replace(SMALL, wipes=0))
    assert with_wipes.marks.budget > 0 and without.marks.budget == 0
    assert with_wipes.kernel_budget == without.kernel_budget == SMALL.strokes * SMALL.points
    assert with_wipes.params.n_points <= with_wipes.kernel_budget
    assert with_wipes.params.n_strokes <= 1.25 * without.params.n_strokes
    assert np.any(with_wipes.params.kind == 1) and not np.any(without.params.kind)
    assert psnr_wipes >= psnr_none + 1.0, (psnr_wipes, psnr_none)


def test_reseeding_and_checkpoints_keep_kinds():
    cfg = replace(SMALL, iterations=60, topology=TopologyConfig(every=10, freeze_last=0))
    f = Fitter(dots_on_dark(), LIGHT_TABLE, ABSORPTION, cfg, "cpu")
    wipes = f.params.kind == 1
    assert wipes.sum() == f.marks.budget and not f.params.background[wipes].any()
    # as many strokes and kernels as without wipes: short wipes lengthen the deposits' curves
    assert f.params.n_strokes == cfg.strokes and f.params.n_points == f.kernel_budget == cfg.strokes * cfg.points
    f.step()
    with torch.no_grad():
        f.params.opacity_logits[np.flatnonzero(wipes)[:3]] = -12.0  # three wipes get pruned
    report = f.apply_topology()
    kind = f.params.kind
    assert report.pruned >= 3 and report.reseeded > 0
    wipe_kernels = np.diff(f.params.offsets.numpy())[kind == 1].sum()
    assert wipe_kernels <= f.wipe_kernel_budget and f.params.n_points <= f.kernel_budget
    state = f.state_dict()
    g = Fitter(dots_on_dark(), LIGHT_TABLE, ABSORPTION, cfg, "cpu")
    g.load_state_dict(state)
    assert np.array_equal(g.params.kind, kind) and torch.equal(g.density(), f.density())


# -- the command line ------------------------------------------------------------------------

@pytest.fixture
def dots_png(tmp_path):
    path = tmp_path / "dots.png"
    Image.fromarray((dots_on_dark(48) * 255).astype(np.uint8)).save(path)
    return path


def test_cli_wipe_options(tmp_path, dots_png, capsys):
    common = ["fit", str(dots_png), "--size", "32", "--strokes", "12", "--points", "4", "--iterations", "3",
              "--device", "cpu", "--no-plan"]
    code, _, err = run_cli(common + ["-o", str(tmp_path / "w"), "--wipes", "3"], capsys)
    assert code == 0, err
    strokes = load_strokes(tmp_path / "w" / "strokes.npz")
    assert strokes.n_wipes >= 1 and strokes.meta["config"]["wipes"] == 3
    code, _, err = run_cli(common + ["-o", str(tmp_path / "n"), "--no-wipe"], capsys)
    assert code == 0, err
    assert load_strokes(tmp_path / "n" / "strokes.npz").n_wipes == 0
    for bad in (["--wipes", "12"], ["--wipes", "2", "--no-wipe"]):
        code, _, err = run_cli(common + ["-o", str(tmp_path / "bad")] + bad, capsys)
        assert code == 1 and err.strip().splitlines()[-1].startswith("Error: "), err
        assert not (tmp_path / "bad" / "strokes.npz").exists()
    code, _, err = run_cli(common + ["-o", str(tmp_path / "bad"), "--wipes", "-1"], capsys)
    assert code == 2 and err.strip().splitlines()[-1].startswith("Error: ")
    for command in ("run", "batch"):  # they share fit's options
        code, out, _ = run_cli([command, "--help"], capsys)
        assert code == 0 and "--wipes" in out and "--no-wipe" in out
