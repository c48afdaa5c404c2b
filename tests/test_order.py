"""Drawing order: regions in plan order, coarse before fine, chained strokes."""

import numpy as np
import pytest
import skimage.data
from scipy.stats import spearmanr

from sandwarp.errors import SandwarpError
from sandwarp.images import resize_long_side
from sandwarp.order import drawing_order, order_strokes, silhouette, travel
from sandwarp.plan import Plan, Region, classify_strokes, make_plan
from sandwarp.strokes import Strokes


def random_strokes(n=300, k=6, h=96, w=128, seed=0):
    """N straight strokes of K kernels anywhere on the canvas, σ from 1 to 12 px."""
    rng = np.random.default_rng(seed)
    start = rng.uniform([0, 0], [w, h], (n, 2))
    angle = rng.uniform(0, 2 * np.pi, n)
    step = rng.uniform(1.0, 3.0, n)
    direction = np.stack([np.cos(angle), np.sin(angle)], 1)
    means = start[:, None, :] + step[:, None, None] * np.arange(k)[None, :, None] * direction[:, None, :]
    sigma = rng.uniform(1.0, 12.0, n)
    scales = np.stack([sigma * rng.uniform(1.0, 2.0, n), sigma], 1)
    return Strokes.from_curves(np.clip(means, 0, [w - 1, h - 1]), scales, rng.uniform(0.2, 0.9, n), h, w,
                               angles=np.repeat(angle, k), order=rng.permutation(n), absorption=np.full(3, 0.5))


def two_region_plan(h=96, w=128):
    yy, xx = np.mgrid[0:h, 0:w]
    subject = (xx - w / 2) ** 2 / (w / 4) ** 2 + (yy - h / 2) ** 2 / (h / 3) ** 2 < 1
    return Plan(h, w, [Region(0, "background", 0, 0, "fill", ~subject),
                       Region(1, "subject", 1, 1, "contour", subject)])


def classified(strokes, plan):
    region, layer = classify_strokes(strokes, plan)
    strokes.region, strokes.layer = region, layer
    return strokes


def background_first_share(order, layer):
    bg, fg = order[layer == 0], order[layer >= 1]
    return float((bg[:, None] < fg[None, :]).mean())


def test_order_is_a_permutation():
    s = random_strokes()
    order = drawing_order(s)
    assert order.dtype == np.int32
    assert sorted(order.tolist()) == list(range(s.n_strokes))
    assert np.array_equal(order_strokes(s).order, order)


def test_background_strokes_before_subject_strokes():
    plan = two_region_plan()
    s = classified(random_strokes(), plan)
    assert 0 < (s.layer == 0).sum() < s.n_strokes
    order = drawing_order(s, plan)
    assert background_first_share(order, s.layer) >= 0.8
    assert background_first_share(s.order, s.layer) < 0.8      # the random order did not


@pytest.mark.parametrize("name", ["chelsea", "coffee"])
def test_background_first_on_photograph_plans(name):
    image = resize_long_side(getattr(skimage.data, name)().astype(np.float32) / 255.0, 128)
    plan = make_plan(image)
    s = random_strokes(n=400, h=plan.height, w=plan.width, seed=3)
    s = classified(s, plan)
    order = drawing_order(s, plan)
    assert background_first_share(order, s.layer) >= 0.8
    # regions one after another in plan order
    seq = np.argsort(order)
    rank = {r.id: r.order for r in plan.regions}
    region_ranks = [rank[int(r)] for r in s.region[seq]]
    assert region_ranks == sorted(region_ranks)


def test_coarse_before_fine_within_a_region():
    plan = two_region_plan()
    s = classified(random_strokes(n=400, seed=5), plan)
    order = drawing_order(s, plan)
    size = s.sizes
    outline, mass = silhouette(s.centres[s.region == 1], size[s.region == 1], plan.region(1).mask, 1.0)
    for rid, members in ((0, np.flatnonzero(s.region == 0)), (1, np.flatnonzero(s.region == 1)[mass])):
        rho, _ = spearmanr(order[members], 1.0 / size[members])
        assert rho > 0.5, f"region {rid}: rank correlation {rho:.2f}"


def test_a_contour_region_starts_with_its_silhouette_traced_around():
    plan = two_region_plan()
    s = classified(random_strokes(n=400, seed=5), plan)
    order = drawing_order(s, plan)
    members = np.flatnonzero(s.region == 1)
    centres = s.centres[members]
    outline, mass = silhouette(centres, s.sizes[members], plan.region(1).mask, 1.0)
    assert len(outline) >= 10 and len(mass) >= 10
    assert order[members[outline]].max() < order[members[mass]].min()
    assert np.array_equal(np.argsort(order[members[outline]]), np.arange(len(outline)))  # traced in angle order
    depth = np.array([plan.region(1).mask[int(y), int(x)] for x, y in centres[outline]])
    assert depth.mean() > 0.5  # silhouette strokes lie on the region's edge, mostly inside


def test_chaining_reduces_travel_versus_random():
    s = random_strokes(n=300, seed=7)
    ordered = travel(s, drawing_order(s))
    rng = np.random.default_rng(0)
    random = np.mean([travel(s, rng.permutation(s.n_strokes)) for _ in range(10)])
    assert ordered < 0.5 * random


def test_chain_sweeps_top_to_bottom_within_a_band():
    s = random_strokes(n=60, seed=9)
    s.scales[:] = 3.0                           # one size: one band
    order = drawing_order(s)
    starts, _ = s.ends
    rho, _ = spearmanr(order, starts[:, 1])
    assert rho > 0.8


def test_unplanned_strokes_ordered_by_layer_and_unknown_regions_refused():
    plan = two_region_plan()
    s = classified(random_strokes(n=120, seed=11), plan)
    s.region[:10] = -1
    s.layer[:5] = 0
    s.layer[5:10] = 1
    order = drawing_order(s, plan)
    # layer-0 strokes of no region come right after the background region, layer-1 ones after the subject
    assert np.all(order[:5] > order[s.region == 0].max()) and np.all(order[:5] < order[s.region == 1].min())
    assert np.all(order[5:10] > order[s.region == 1].max())
    s.region[0] = 7
    with pytest.raises(SandwarpError, match="region"):
        drawing_order(s, plan)


def test_without_plan_layers_go_back_to_front():
    s = random_strokes(n=100, seed=13)
    s.layer = (np.arange(100) % 3).astype(np.int32)
    order = drawing_order(s)
    for lo in (0, 1):
        assert order[s.layer == lo].max() < order[s.layer == lo + 1].min()


def test_classify_and_order_after_a_fit():
    from sandwarp.order import classify_and_order

    plan = two_region_plan()
    s = random_strokes(n=80, seed=17)
    out = classify_and_order(s, plan)
    region, layer = classify_strokes(s, plan)
    assert np.array_equal(out.region, region) and np.array_equal(out.layer, layer)
    assert np.array_equal(out.order, drawing_order(out, plan))
    assert background_first_share(out.order, out.layer) == 1.0


def with_wipes(strokes, share=0.25, seed=1):
    rng = np.random.default_rng(seed)
    strokes.kind = (rng.random(strokes.n_strokes) < share).astype(np.int8)
    return strokes


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_wipe_comes_after_the_deposits_it_overlaps(seed):
    from sandwarp.order import last_overlapped_deposit, wipes_follow_deposits

    strokes = with_wipes(random_strokes(n=200, seed=seed), seed=seed)
    assert not wipes_follow_deposits(strokes)  # a random order breaks the rule
    plan = two_region_plan()
    ordered = order_strokes(classified(strokes, plan), plan)
    assert wipes_follow_deposits(ordered)
    last = last_overlapped_deposit(ordered, ordered.order)
    wipe = ordered.kind == 1
    assert (last[wipe] >= 0).sum() > 0.5 * wipe.sum()  # the rule binds: most wipes overlap some deposit
    # deposits keep the order the regions and bands gave them
    dep = ~wipe
    plain = drawing_order(strokes.__class__(**{**strokes.__dict__, "kind": np.zeros_like(strokes.kind)}), plan)
    assert (np.argsort(np.argsort(ordered.order[dep])) == np.argsort(np.argsort(plain[dep]))).all()


def test_wipe_overlap_is_the_3_sigma_discs():
    from sandwarp.order import last_overlapped_deposit

    s = random_strokes(n=2, k=1)
    s.means[:] = [[10.0, 10.0], [25.0, 10.0]]
    s.scales[:] = [[3.0, 2.0], [3.0, 3.0]]
    s.kind = np.array([0, 1], np.int8)
    order = np.array([1, 0])
    assert last_overlapped_deposit(s, order)[1] == 1  # 15 px apart < 9 + 9
    s.means[1] = [29.0, 10.0]
    assert last_overlapped_deposit(s, order)[1] == -1  # 19 px apart ≥ 9 + 9
