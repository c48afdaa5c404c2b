"""Image and strokes-file inputs: what just works, and what is refused with one clear line."""

import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from sandwarp.errors import SandwarpError
from sandwarp.images import load_image
from sandwarp.strokes import STROKES_FORMAT, Strokes, load_strokes, save_strokes


def photo(size=64):
    import skimage.data

    from sandwarp.images import resize_long_side

    return resize_long_side(skimage.data.astronaut().astype(np.float32) / 255, size)


@pytest.mark.parametrize("mode", ["RGB", "L", "RGBA", "P", "I;16", "LA"])
def test_image_modes_load_as_rgb(tmp_path, mode):
    rgb = (photo() * 255).astype(np.uint8)
    im = Image.fromarray(rgb)
    if mode == "I;16":
        im = Image.fromarray((rgb[..., 0].astype(np.uint16) * 257))
    elif mode != "RGB":
        im = im.convert(mode)
    path = tmp_path / "x.png"
    im.save(path)
    out = load_image(path)
    assert out.shape == (64, 64, 3) and out.dtype == np.float32
    assert 0.0 <= out.min() and out.max() <= 1.0 and out.std() > 0.05


def test_rgba_is_composited_over_the_light_table(tmp_path):
    a = np.zeros((20, 20, 4), dtype=np.uint8)
    Image.fromarray(a, "RGBA").save(tmp_path / "clear.png")
    assert np.allclose(load_image(tmp_path / "clear.png"), 1.0)


def test_large_image_is_downscaled(tmp_path):
    big = np.random.default_rng(0).integers(0, 255, size=(1200, 1600, 3), dtype=np.uint8)
    Image.fromarray(big).save(tmp_path / "big.jpg", quality=80)
    out = load_image(tmp_path / "big.jpg", max_side=200)
    assert out.shape == (150, 200, 3)


def png_header_only(path, width, height):
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 10)))


def test_bad_images_are_refused(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "text.png").write_text("not an image")
    good = tmp_path / "good.png"
    Image.fromarray((photo() * 255).astype(np.uint8)).save(good)
    (tmp_path / "trunc.png").write_bytes(good.read_bytes()[:200])
    Image.fromarray(np.zeros((8, 40, 3), dtype=np.uint8)).save(tmp_path / "tiny.png")
    png_header_only(tmp_path / "huge.png", 20000, 20000)
    cases = {"missing.png": "not found", "empty.png": "empty", "text.png": "cannot read",
             "trunc.png": "cannot read", "tiny.png": "16 px", "huge.png": "MP"}
    for name, words in cases.items():
        with pytest.raises(SandwarpError, match=words):
            load_image(tmp_path / name)


def tiny_strokes():
    return Strokes.from_curves([[[1, 2], [3, 4]], [[5, 6]]], (1.0, 1.0), [0.5, 0.2], 20, 30, absorption=np.ones(3),
                               region=[-1, 0], layer=[0, 1], order=[1, 0], meta={"a": 1})


def test_strokes_round_trip(tmp_path):
    s = tiny_strokes()
    save_strokes(tmp_path / "s.npz", s)
    t = load_strokes(tmp_path / "s.npz", require_order=True)
    for name in ("offsets", "means", "angles", "scales", "opacity", "region", "layer", "order"):
        assert np.array_equal(getattr(s, name), getattr(t, name))
    assert t.meta == {"a": 1} and (t.height, t.width) == (20, 30)


def test_bad_strokes_files_are_refused(tmp_path):
    s = tiny_strokes()
    save_strokes(tmp_path / "s.npz", s)
    data = dict(np.load(tmp_path / "s.npz"))
    np.savez(tmp_path / "v3.npz", **{**data, "format": np.array("sandwarp.strokes/3")})
    nan = data["means"].copy()
    nan[0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", **{**data, "means": nan})
    np.savez(tmp_path / "noorder.npz", **{k: v for k, v in data.items() if k != "order"})
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04junk")
    with pytest.raises(SandwarpError, match=STROKES_FORMAT):
        load_strokes(tmp_path / "v3.npz")
    with pytest.raises(SandwarpError, match="NaN"):
        load_strokes(tmp_path / "nan.npz")
    with pytest.raises(SandwarpError, match="order"):
        load_strokes(tmp_path / "noorder.npz", require_order=True)
    with pytest.raises(SandwarpError, match="cannot read"):
        load_strokes(tmp_path / "junk.npz")


def test_coherence_of_strokes_and_of_grouped_one_point_strokes():
    from sandwarp.strokes import coherent_fraction

    s = tiny_strokes()  # stroke 0: points 2.8 px apart with σ 1 → broken; stroke 1: one point
    assert coherent_fraction(s) == 0.5
    s.scales[:] = 2.0
    assert coherent_fraction(s) == 1.0
    # the same three points as one-point strokes grouped into one curve
    single = Strokes.from_curves(s.means[:, None], (2.0, 2.0), 0.5, 20, 30, angles=s.angles,
                                 background=s.background, absorption=s.absorption)
    assert coherent_fraction(single, groups=np.array([0, 0, 0])) == 1.0
    single.scales[:] = 1.0
    assert coherent_fraction(single, groups=np.array([0, 0, 0])) == 0.0
    assert coherent_fraction(single) == 1.0
