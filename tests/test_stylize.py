"""Stylization keeps the picture: luminance correlated with the input, contrast kept, on the colour
line; the colour model is one for numpy and torch, and its inverse undoes it."""

import numpy as np
import pytest
import skimage.data
import torch

from sandwarp.colour import composite, full_density, least_squares_density
from sandwarp.stylize import ABSORPTION, LIGHT_TABLE, StyleConfig, luminance, stylize, stylize_density


@pytest.mark.parametrize("name", ["astronaut", "chelsea", "coffee", "camera", "rocket", "coins", "moon"])
def test_target_is_faithful(name):
    im = getattr(skimage.data, name)().astype(np.float32) / 255
    if im.ndim == 2:
        im = np.repeat(im[..., None], 3, axis=2)
    target = stylize(im)
    li, lt = luminance(im), luminance(target)
    assert np.corrcoef(li.ravel(), lt.ravel())[0, 1] > 0.95
    assert lt.std() >= 0.6 * li.std()


def test_target_lies_on_the_renderers_colour_line():
    im = skimage.data.chelsea().astype(np.float32) / 255
    s = stylize_density(im)
    assert s.min() >= 0 and s.max() <= 1.0 + 1e-6
    t = stylize(im)
    assert np.allclose(t, np.clip(LIGHT_TABLE - ABSORPTION * s[..., None], 0, None), atol=1e-6)


def test_constant_image_is_bare_light_table_and_grain_is_seeded():
    flat = np.full((32, 32, 3), 0.4, np.float32)
    assert np.allclose(stylize(flat), LIGHT_TABLE)
    im = skimage.data.coffee().astype(np.float32)[:64, :64] / 255
    a = stylize(im, config=StyleConfig(grain=0.2, seed=3))
    b = stylize(im, config=StyleConfig(grain=0.2, seed=3))
    assert np.array_equal(a, b) and not np.array_equal(a, stylize(im))


def test_colour_model_is_one_for_numpy_and_torch_and_its_inverse_undoes_it():
    s = np.random.default_rng(5).uniform(0, 1, (9, 11)).astype(np.float32)  # no channel reaches black
    colour = composite(s, LIGHT_TABLE, ABSORPTION)
    b, c = torch.from_numpy(LIGHT_TABLE), torch.from_numpy(ABSORPTION)
    tensor = composite(torch.from_numpy(s), b, c)
    assert colour.dtype == np.float32 and colour.shape == (9, 11, 3)
    assert torch.allclose(tensor, torch.from_numpy(colour), atol=1e-7)
    assert np.allclose(least_squares_density(colour, LIGHT_TABLE, ABSORPTION), s, atol=1e-5)
    assert torch.allclose(least_squares_density(tensor, b, c), torch.from_numpy(s), atol=1e-5)
    full = np.array([[full_density(LIGHT_TABLE, ABSORPTION), 5.0]], np.float32)
    assert np.allclose(composite(full, LIGHT_TABLE, ABSORPTION), 0.0, atol=1e-6)  # black from s_full on
