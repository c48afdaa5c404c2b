"""Semantic planning: the classical planner, the reviewer, plan files, the stroke classifier, SAM hook."""

import json
import sys
import types

import numpy as np
import pytest
import skimage.data
from PIL import Image

from cli_helpers import run_cli
from sandwarp.errors import SandwarpError
from sandwarp.images import resize_long_side
from sandwarp.plan import LAYER_NAMES, Plan, Region, classify_strokes, load_plan, make_plan, review_plan, save_plan
from sandwarp.plan.review import container_of
from sandwarp.plan.sam import refine_with_sam
from sandwarp.strokes import Strokes

PHOTOS = ["astronaut", "chelsea", "coffee"]


def photo(name, side=128):
    return resize_long_side(getattr(skimage.data, name)().astype(np.float32) / 255.0, side)


@pytest.fixture(scope="module")
def plans():
    return {name: (photo(name), make_plan(photo(name))) for name in PHOTOS}



def box_plan(h=60, w=80, order_disk_first=False):
    """Background, a square 'body' and a disk inside the body (the disk possibly ordered first)."""
    yy, xx = np.mgrid[0:h, 0:w]
    body = (xx >= 20) & (xx < 60) & (yy >= 10) & (yy < 50)
    disk = (xx - 40) ** 2 + (yy - 30) ** 2 < 8 ** 2
    regions = [Region(0, "background", 0, 0, "fill", ~body),
               Region(1, "body", 1, 2 if order_disk_first else 1, "contour", body & ~disk),
               Region(2, "eye", 2, 1 if order_disk_first else 2, "detail", disk)]
    return Plan(h, w, regions)


# ------------------------------------------------------------------------- classical planner

@pytest.mark.parametrize("name", PHOTOS)
def test_plan_partitions_the_photo_back_to_front(plans, name):
    image, plan = plans[name]
    h, w = image.shape[:2]
    assert (plan.height, plan.width) == (h, w)
    cover = plan.masks().sum(axis=0)
    assert np.all(cover == 1), "regions must cover the image exactly once"
    orders = [r.order for r in plan.ordered()]
    assert orders == list(range(len(plan.regions)))
    first = plan.ordered()[0]
    assert first.layer == 0 and first.layer_name == "backdrop" and first.method == "fill"
    subjects = [r for r in plan.regions if not r.is_background]
    assert subjects, "a photograph with a clear subject has a subject region"
    assert sum(r.area for r in subjects) > 0.05 * h * w
    assert 2 <= len(plan.regions) <= 16
    names = [r.layer_name for r in plan.ordered()]
    back = [n for n in names if n in ("backdrop", "ground")]
    assert names[:len(back)] == sorted(back), "backdrop, then ground, before every subject"
    assert names[len(back)] == "subject", "a subject's part comes before its details"
    assert all(r.layer == LAYER_NAMES.index(r.layer_name) for r in plan.regions)
    assert plan.notes and any(n.startswith("reviewer") for n in plan.notes)


def test_synthetic_subject_found_and_featureless_image_has_none():
    yy, xx = np.mgrid[0:100, 0:120]
    disk = (xx - 60) ** 2 + (yy - 50) ** 2 < 30 ** 2
    image = np.ones((100, 120, 3), np.float32)
    image[disk] = [0.8, 0.2, 0.1]
    plan = make_plan(image)
    subject = np.any([r.mask for r in plan.regions if not r.is_background], axis=0)
    assert (subject & disk).sum() / (subject | disk).sum() > 0.9
    assert len([r for r in plan.regions if r.layer_name == "subject"]) >= 2          # 24 % of the image: split
    flat = make_plan(np.full((64, 64, 3), 0.5, np.float32))
    assert [(r.label, r.layer_name) for r in flat.regions] == [("backdrop", "backdrop")]
    assert "no distinct subject" in flat.notes[0]


def test_large_subject_is_split_into_parts(plans):
    _, plan = plans["coffee"]
    parts = [r for r in plan.regions if r.layer_name == "subject"]
    assert len(parts) >= 2


def test_containment_respected_in_photo_plans(plans):
    for _, plan in plans.values():
        for r in plan.regions:
            box = container_of(r, plan.regions)
            if box is not None:
                assert r.order > box.order


# ---------------------------------------------------------------------------------- reviewer

def test_reviewer_moves_enclosed_region_after_its_container():
    plan = box_plan(order_disk_first=True)
    fixed = review_plan(plan)
    eye, body = fixed.region(2), fixed.region(1)
    assert eye.order > body.order
    assert any("enclosed" in n for n in fixed.notes)


def test_reviewer_orders_nested_regions_outside_in():
    h, w = 80, 80
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - 40, yy - 40)
    rings = [r >= 30, (r >= 18) & (r < 30), (r >= 8) & (r < 18), r < 8]       # outermost … innermost
    plan = Plan(h, w, [Region(i, f"ring {i}", i, 3 - i, "fill", m) for i, m in enumerate(rings)])
    fixed = review_plan(plan)
    assert [reg.id for reg in fixed.ordered()] == [0, 1, 2, 3]
    assert sum("enclosed" in n for n in fixed.notes) >= 2


def test_reviewer_fixes_overlap_gap_and_tiny_region():
    plan = box_plan()
    bg, body, eye = plan.regions
    hole = np.zeros_like(bg.mask)
    hole[0:3, 0:3] = True                      # a gap in the coverage
    speck = np.zeros_like(bg.mask)
    speck[55, 5] = True                        # a one-pixel region
    regions = [Region(0, "background", 0, 0, "fill", bg.mask & ~hole & ~speck),
               Region(1, "body", 1, 1, "contour", body.mask | eye.mask),   # overlaps the eye
               eye, Region(3, "speck", 2, 3, "detail", speck)]
    fixed = review_plan(Plan(plan.height, plan.width, regions))
    assert np.all(fixed.masks().sum(axis=0) == 1)
    assert {r.id for r in fixed.regions} == {0, 1, 2}
    assert fixed.region(2).mask.sum() == eye.mask.sum()      # the later-drawn region keeps the overlap
    text = " ".join(fixed.notes)
    assert "several regions" in text and "no region" in text and "tiny" in text
    assert [r.order for r in fixed.ordered()] == [0, 1, 2]


# -------------------------------------------------------------------------------- plan files

def test_plan_file_round_trip(tmp_path, plans):
    image, plan = plans["chelsea"]
    path = save_plan(tmp_path / "plan", plan, image)
    assert (tmp_path / "plan" / "preview.png").is_file()
    with Image.open(tmp_path / "plan" / "preview.png") as im:
        assert min(im.size) >= 128
    doc = json.loads(path.read_text())
    assert doc["format"] == "sandwarp.plan/1"
    assert {"id", "label", "layer", "order", "method", "mask", "bbox", "area"} <= set(doc["regions"][0])
    back = load_plan(path)
    assert [(r.id, r.label, r.layer, r.order, r.method) for r in back.ordered()] == \
           [(r.id, r.label, r.layer, r.order, r.method) for r in plan.ordered()]
    for a, b in zip(back.ordered(), plan.ordered()):
        assert np.array_equal(a.mask, b.mask)
    assert back.notes == plan.notes
    same_dir = load_plan(tmp_path / "plan")                  # the folder works too
    assert len(same_dir.regions) == len(plan.regions)
    save_plan(tmp_path / "plan", box_plan(image.shape[0], image.shape[1]))   # another plan, same folder
    assert len(list((tmp_path / "plan" / "masks").glob("*.png"))) == 3
    assert len(load_plan(tmp_path / "plan").regions) == 3


def test_plan_masks_resampled_to_fit_size(tmp_path):
    plan = box_plan(60, 80)
    save_plan(tmp_path / "p", plan)
    big = load_plan(tmp_path / "p", 120, 160)
    assert all(r.mask.shape == (120, 160) for r in big.regions)
    frac = big.region(1).mask.mean()
    assert abs(frac - plan.region(1).mask.mean()) < 0.02
    with pytest.raises(SandwarpError, match="aspect"):
        load_plan(tmp_path / "p", 100, 100)


def _edit(tmp_path, change):
    save_plan(tmp_path / "p", box_plan())
    path = tmp_path / "p" / "plan.json"
    doc = json.loads(path.read_text())
    change(doc, tmp_path / "p")
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("change, message", [
    (lambda d, p: d.update(format="sandwarp.plan/2"), "format"),
    (lambda d, p: d["regions"][1].update(order=d["regions"][0]["order"]), "share drawing order"),
    (lambda d, p: d["regions"][0].update(mask="masks/none.png"), "not found"),
    (lambda d, p: Image.new("L", (10, 10), 255).save(p / d["regions"][0]["mask"]), "10x10"),
    (lambda d, p: Image.new("L", (80, 60), 0).save(p / d["regions"][0]["mask"]), "empty"),
    (lambda d, p: d["regions"][2].update(method="paint"), "method"),
    (lambda d, p: d["regions"][2].pop("layer"), "layer"),
    (lambda d, p: d["regions"][2].update(id=0), "id"),
])
def test_bad_plan_files_are_refused(tmp_path, change, message):
    path = _edit(tmp_path, change)
    with pytest.raises(SandwarpError, match=message):
        load_plan(path)


def test_unreadable_plan_json(tmp_path):
    (tmp_path / "plan.json").write_text("{not json")
    with pytest.raises(SandwarpError):
        load_plan(tmp_path / "plan.json")
    with pytest.raises(SandwarpError, match="not found"):
        load_plan(tmp_path / "missing.json")


# ------------------------------------------------------------------------------------------ CLI

def test_cli_plan_writes_plan(tmp_path, capsys):
    Image.fromarray(skimage.data.coffee()).save(tmp_path / "coffee.png")
    code, out, err = run_cli(["plan", str(tmp_path / "coffee.png"), "-o", str(tmp_path / "plan"), "--size", "96"],
                             capsys)
    assert code == 0, err
    plan = load_plan(tmp_path / "plan")
    assert plan.width == 96 and "regions" in out


@pytest.mark.parametrize("case", ["missing image", "broken image", "output is a file", "output under a file",
                                  "missing SAM checkpoint"])
def test_cli_plan_bad_input(tmp_path, capsys, case):
    image = tmp_path / "in.png"
    Image.fromarray(skimage.data.coffee()[:64, :64]).save(image)
    out = tmp_path / "plan"
    extra = []
    if case == "missing image":
        image = tmp_path / "nope.png"
    elif case == "broken image":
        image.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    elif case == "output is a file":
        out.write_text("x")
    elif case == "output under a file":
        (tmp_path / "blocker").write_text("x")
        out = tmp_path / "blocker" / "plan"
    else:
        extra = ["--sam-checkpoint", str(tmp_path / "sam_vit_b.pth")]
    code, _, err = run_cli(["plan", str(image), "-o", str(out)] + extra, capsys)
    assert code == 1
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and lines[0].startswith("Error: ")
    assert out.is_file() if case == "output is a file" else not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


# ---------------------------------------------------------------------------------- classifier

def _strokes(points, scales, h=60, w=80):
    return Strokes.from_curves(points, scales, 0.5, h, w, absorption=np.full(3, 0.5))


def test_classifier_majority_and_scaled_coordinates():
    plan = box_plan()
    pts = [np.array([[5, 5], [8, 5], [11, 5]]),                   # background
           np.array([[25, 20], [30, 20], [35, 20]]),              # body
           np.array([[38, 30], [40, 30], [42, 30], [55, 30]]),    # mostly the eye
           np.array([[15, 30], [22, 30], [26, 30]])]              # 1 background, 2 body
    region, layer = classify_strokes(_strokes(pts, [[4, 4]] * 4), plan)
    assert region.tolist() == [0, 1, 2, 1]
    assert layer.tolist() == [0, 1, 2, 1]
    doubled = _strokes([p * 2 for p in pts], [[8, 8]] * 4, h=120, w=160)   # same strokes at twice the size
    assert classify_strokes(doubled, plan)[0].tolist() == [0, 1, 2, 1]


def test_classifier_places_strokes_outside_every_mask_by_place_and_shape():
    h, w = 60, 80
    left = np.zeros((h, w), bool)
    left[:, :30] = True
    right = np.zeros((h, w), bool)
    right[:, 50:] = True
    plan = Plan(h, w, [Region(0, "left", 0, 0, "fill", left), Region(1, "right", 1, 1, "contour", right)])
    pts = [np.array([[10, 10], [12, 10]]), np.array([[60, 10], [62, 10]]),
           np.array([[34, 40], [35, 40]]),            # in the gap, nearer the left
           np.array([[45, 40], [46, 40]]),            # in the gap, nearer the right
           np.array([[-30, 40], [-28, 40]])]          # off the canvas on the left
    region, layer = classify_strokes(_strokes(pts, [[6, 6], [1.5, 1.5], [6, 6], [1.5, 1.5], [6, 6]]), plan)
    assert region.tolist() == [0, 1, 0, 1, 0]
    # a fine stroke midway goes to the region of fine strokes
    mid = _strokes(pts[:2] + [np.array([[40, 40], [40.5, 40]])], [[6, 6], [1.5, 1.5], [1.5, 1.5]])
    assert classify_strokes(mid, plan)[0].tolist()[2] == 1


# ----------------------------------------------------------------------------------------- SAM

def test_sam_skipped_without_package(tmp_path, monkeypatch):
    ckpt = tmp_path / "sam_vit_b.pth"
    ckpt.write_bytes(b"weights")
    monkeypatch.setitem(sys.modules, "segment_anything", None)   # import fails
    plan = box_plan()
    out = refine_with_sam(np.ones((60, 80, 3), np.float32), plan, ckpt)
    assert "skipped" in out.notes[-1]
    with pytest.raises(SandwarpError, match="not found"):
        refine_with_sam(np.ones((60, 80, 3), np.float32), plan, tmp_path / "missing.pth")


def test_sam_refines_subject_masks_with_a_predictor(tmp_path, monkeypatch):
    """The SAM code path with a stand-in predictor that returns the true (square) body mask."""
    ckpt = tmp_path / "sam_vit_l_0b3195.pth"
    ckpt.write_bytes(b"weights")
    plan = box_plan()
    truth = plan.region(1).mask | plan.region(2).mask
    calls = {}

    class Model:
        def to(self, device):
            calls["device"] = device
            return self

        def eval(self):
            return self

    class Predictor:
        def __init__(self, model):
            pass

        def set_image(self, image):
            calls["image"] = image.shape, image.dtype

        def predict(self, point_coords, point_labels, box, multimask_output):
            calls.setdefault("boxes", []).append(box.tolist())
            return np.stack([truth, np.zeros_like(truth)]), np.array([0.9, 0.1]), None

    def build(checkpoint):
        calls["checkpoint"] = checkpoint
        return Model()

    fake = types.SimpleNamespace(SamPredictor=Predictor, sam_model_registry={"vit_l": build})
    monkeypatch.setitem(sys.modules, "segment_anything", fake)
    out = refine_with_sam(np.ones((60, 80, 3), np.float32), plan, ckpt)
    assert calls["checkpoint"] == str(ckpt) and calls["image"] == ((60, 80, 3), np.uint8)
    assert np.array_equal(out.region(1).mask, truth)            # IoU(body, truth) ≥ 0.5: replaced
    assert np.array_equal(out.region(0).mask, plan.region(0).mask)  # background untouched
    assert "vit_l" in out.notes[-1]
    reviewed = review_plan(out)
    assert np.all(reviewed.masks().sum(axis=0) == 1)


# ------------------------------------------------------------------------- fit initialisation

def test_stroke_budget_follows_area_and_detail():
    from sandwarp.plan import background_mask, sample_in_region, stroke_budget

    h, w = 60, 80
    left = np.zeros((h, w), bool)
    left[:, :40] = True
    plan = Plan(h, w, [Region(0, "flat", 0, 0, "fill", left), Region(1, "busy", 1, 1, "contour", ~left)])
    image = np.full((h, w, 3), 0.5, np.float32)
    image[:, 40:] = ((np.indices((h, 40)) // 4).sum(0) % 2)[..., None]     # a checkerboard on the right
    budget = stroke_budget(plan, 101, image)
    assert sum(budget.values()) == 101 and budget[1] > 3 * budget[0] >= 3
    assert stroke_budget(plan, 100) == {0: 50, 1: 50}                     # area alone
    pts = sample_in_region(plan, 1, 500, np.random.default_rng(0))
    assert pts.shape == (500, 2) and np.all(pts[:, 0] >= 40) and np.all(pts[:, 0] < 80)
    big = sample_in_region(plan, 1, 50, np.random.default_rng(0), height=120, width=160)
    assert np.all(big[:, 0] >= 80)
    assert np.array_equal(background_mask(plan), left)


@pytest.mark.parametrize("change", [lambda d, p: d.update(format="sandwarp.plan/0"),
                                    lambda d, p: Image.new("L", (30, 20), 255).save(p / d["regions"][1]["mask"]),
                                    lambda d, p: d["regions"][2].update(order=0)])
def test_cli_fit_refuses_bad_plan_files(tmp_path, capsys, change):
    plan_path = _edit(tmp_path, change)
    Image.fromarray(skimage.data.coffee()[:120, :160]).save(tmp_path / "in.png")
    out = tmp_path / "fit"
    code, _, err = run_cli(["fit", str(tmp_path / "in.png"), "-o", str(out), "--plan", str(plan_path),
                            "--device", "cpu", "--iterations", "1"], capsys)
    assert code == 1
    lines = [line for line in err.strip().splitlines() if line and not line.startswith("device:")]
    assert len(lines) == 1 and lines[0].startswith("Error: "), err
    assert not out.exists()
