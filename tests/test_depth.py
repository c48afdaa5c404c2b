"""Depth cues of the planner (horizon, bands, figures) and the layer names of a plan."""

import json

import numpy as np
import pytest
import skimage.data
from skimage.transform import resize

from sandwarp.errors import SandwarpError
from sandwarp.plan import LAYER_NAMES, Plan, Region, load_plan, make_plan, save_plan
from sandwarp.plan.depth import analyse_bands, figure_mask, is_ground_band, spans_width


def sky_and_ground(h=96, w=128, horizon=60, figure=None):
    """A vertical sky gradient over a grass texture below ``horizon``; ``figure``: (mask, rgb)."""
    y = np.linspace(0, 1, h)[:, None, None]
    image = ((1 - y) * np.array([0.45, 0.6, 0.9]) + y * np.array([0.85, 0.85, 0.9])) * np.ones((1, w, 1))
    grass = resize(skimage.data.grass(), (h, w), anti_aliasing=True)[..., None]
    image[horizon:] = (0.25 + 0.5 * grass * np.array([0.6, 0.9, 0.4]))[horizon:]
    if figure is not None:
        mask, rgb = figure
        image[mask] = rgb
    return image.astype(np.float32)


def standing_box(h=96, w=128, top=30, bottom=75, left=50, right=75):
    mask = np.zeros((h, w), bool)
    mask[top:bottom, left:right] = True
    return mask


def test_horizon_found_where_sky_meets_ground():
    bands = analyse_bands(sky_and_ground(horizon=60))
    assert bands.horizon is not None and abs(bands.horizon - 60) <= 3
    wall = np.tile(resize(skimage.data.brick(), (96, 128))[..., None], (1, 1, 3)).astype(np.float32)
    assert analyse_bands(wall).horizon is None


@pytest.mark.parametrize("colour", [(0.1, 0.05, 0.05), (0.95, 0.9, 0.85)])
def test_a_figure_standing_on_the_ground_stands_out_of_both_bands(colour):
    box = standing_box()
    bands = analyse_bands(sky_and_ground(figure=(box, colour)))
    figure = figure_mask(bands)
    assert (figure & box).sum() / box.sum() > 0.9            # found, legs below the horizon included
    assert (figure & ~box).sum() < 1.2 * box.sum()  # a halo of the smoothing, not the ground nor the sky


def test_ground_bands_are_no_figures():
    band = np.zeros((96, 128), bool)
    band[70:] = True
    assert spans_width(band) and is_ground_band(band)
    assert not is_ground_band(standing_box())
    hill = band.copy()
    hill[40:70, 40:90] = True  # a figure rising out of the band: not flat-topped
    assert not is_ground_band(hill)


def test_plan_layers_backdrop_ground_subject_in_order():
    box = standing_box()
    plan = make_plan(sky_and_ground(figure=(box, (0.1, 0.05, 0.05))))
    names = [r.layer_name for r in plan.ordered()]
    assert names[0] == "backdrop" and "ground" in names and "subject" in names
    assert names.index("ground") < names.index("subject")
    assert max(i for i, n in enumerate(names) if n == "backdrop") < names.index("ground")
    subject = np.any([r.mask for r in plan.regions if not r.is_background], axis=0)
    assert (subject & box).sum() / (subject | box).sum() > 0.85
    assert any("horizon at" in n for n in plan.notes)


def test_layer_names_round_trip_and_default_and_are_checked(tmp_path):
    h, w = 32, 40
    top = np.zeros((h, w), bool)
    top[:16] = True
    plan = Plan(h, w, [Region(0, "sky", 0, 0, "fill", top, "backdrop"),
                       Region(1, "field", 1, 1, "fill", ~top, "ground")])
    save_plan(tmp_path / "p", plan)
    doc = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert [r["layer_name"] for r in doc["regions"]] == ["backdrop", "ground"]
    assert [r.layer_name for r in load_plan(tmp_path / "p").ordered()] == ["backdrop", "ground"]
    for r in doc["regions"]:
        del r["layer_name"]  # a plan written before names: 0 → backdrop, others subjects
    (tmp_path / "p" / "plan.json").write_text(json.dumps(doc))
    assert [r.layer_name for r in load_plan(tmp_path / "p").ordered()] == ["backdrop", "subject"]
    doc["regions"][1]["layer_name"] = "foreground"
    (tmp_path / "p" / "plan.json").write_text(json.dumps(doc))
    with pytest.raises(SandwarpError, match="layer name"):
        load_plan(tmp_path / "p")
    assert LAYER_NAMES == ("backdrop", "ground", "subject", "detail")


@pytest.mark.parametrize("shape", [(8, 40), (3, 192), (192, 3), (5, 5)])
def test_planning_thin_and_tiny_images(shape):
    image = np.random.default_rng(0).random(shape + (3,)).astype(np.float32)
    plan = make_plan(image)
    assert np.all(plan.masks().sum(axis=0) == 1)
