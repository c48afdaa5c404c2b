"""Learned perceptual metrics in plain torch: LPIPS (AlexNet, Zhang et al. 2018) and FID
(InceptionV3 pool features, Heusel et al. 2017). Both need user-given weights (a state_dict
saved with ``torch.save``); nothing is downloaded.

**LPIPS weights** (``load_lpips``): one state_dict with the AlexNet backbone and the five
linear heads, in either layout
  * that of ``lpips.LPIPS(net="alex").state_dict()``: ``net.slice{1..5}.{i}.weight|bias`` and
    ``lin{0..4}.model.1.weight`` (``lins.*`` and ``scaling_layer.*`` duplicates are ignored), or
  * torchvision's AlexNet ``features.{i}.weight|bias`` (``classifier.*`` ignored) merged with the
    LPIPS v0.1 heads file (``lin{0..4}.model.1.weight``).
LPIPS(x, y) = Σ_l mean_{h,w} w_l · (n(f_l(x)) − n(f_l(y)))², with f_l the five ReLU outputs of
AlexNet on inputs scaled to [−1, 1] and then shifted/scaled by the LPIPS constants, n the
unit-normalisation over channels and w_l the non-negative 1×1 head weights. 0 for identical
images; images need at least 32 px a side.

**Inception weights** (``load_inception``): torchvision's ``inception_v3`` state_dict layout
(``Conv2d_1a_3x3.conv.weight``, ``Mixed_5b.branch1x1.bn.running_mean``, …; ``AuxLogits.*``
ignored). A file whose ``fc.weight`` has 1008 rows is the TensorFlow FID network ported by
pytorch-fid (``pt_inception-2015-12-05``), and the network then pools as TensorFlow did
(average pools exclude the padding, the last block max-pools), so scores match the usual FID.
Features: each image resized (bilinear) to 299×299, scaled to [−1, 1], the 2048-d average pool
after Mixed_7c.

**FID** is defined over two *sets* of images: the Fréchet distance between Gaussians fitted to
their pool features. For one generated image against one target (``patch_fid``) the sets are
the image's square crops of side ¼ of its shorter side at a stride of half a crop (7×7 = 49 crops
of a square image), each resized to 299. With fewer samples than 2048 the covariances are
singular and the value is biased upward: compare only FIDs computed with the same settings.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sandwarp.errors import SandwarpError

# ---------------------------------------------------------------------------------------------
# weight files


def read_state_dict(path: str | os.PathLike, what: str) -> dict[str, torch.Tensor]:
    """Load a state_dict (tensors only, ``weights_only``) from ``path``; SandwarpError if unreadable."""
    path = Path(path)
    if not path.is_file():
        raise SandwarpError(f"{what} weights not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or foreign files
        raise SandwarpError(f"cannot read {what} weights {path}: {type(exc).__name__}: "
                            f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
    if isinstance(obj, dict) and set(obj) == {"state_dict"} and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise SandwarpError(f"{what} weights {path} are not a state_dict of tensors")
    return obj


def load_into(module: nn.Module, weights: dict[str, torch.Tensor], path, what: str,
              optional: Callable[[str], bool] = lambda k: False) -> None:
    """Copy ``weights`` into ``module`` after checking every key and shape; SandwarpError otherwise.

    Keys of ``module`` for which ``optional(key)`` holds may be absent (their values stay).
    """
    expected = module.state_dict()
    for key, tensor in weights.items():
        if key not in expected:
            raise SandwarpError(f"{what} weights {path}: unexpected entry {key!r} (not this network's layout)")
        if tuple(tensor.shape) != tuple(expected[key].shape):
            raise SandwarpError(f"{what} weights {path}: {key} has shape {tuple(tensor.shape)}, "
                                f"expected {tuple(expected[key].shape)}")
        if not torch.is_floating_point(tensor) and torch.is_floating_point(expected[key]):
            raise SandwarpError(f"{what} weights {path}: {key} is not a floating-point tensor")
        if torch.is_floating_point(tensor) and not torch.isfinite(tensor).all():
            raise SandwarpError(f"{what} weights {path}: {key} contains NaN or infinity")
    missing = [k for k in expected if k not in weights and not optional(k)]
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        raise SandwarpError(f"{what} weights {path}: missing {missing[0]!r}{more}")
    merged = {k: weights[k].to(expected[k].dtype) if k in weights else v for k, v in expected.items()}
    module.load_state_dict(merged, strict=True)


def to_nchw(images: np.ndarray | Sequence[np.ndarray], device) -> torch.Tensor:
    """(H, W, 3) or (N, H, W, 3) uint8/float [0, 1] images → (N, 3, H, W) float32 tensor on ``device``."""
    a = np.asarray(images)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[-1] != 3:
        raise SandwarpError(f"expected (H, W, 3) RGB images, got shape {a.shape[1:]}")
    a = a.astype(np.float32) / 255.0 if a.dtype == np.uint8 else np.clip(a.astype(np.float32), 0.0, 1.0)
    return torch.from_numpy(np.ascontiguousarray(a)).permute(0, 3, 1, 2).to(device)


# ---------------------------------------------------------------------------------------------
# LPIPS

ALEX_CHANNELS = (64, 192, 384, 256, 256)
LPIPS_SHIFT = (-0.030, -0.088, -0.188)
LPIPS_SCALE = (0.458, 0.448, 0.450)
LPIPS_MIN_SIDE = 32
# torchvision ``features`` index → LPIPS slice holding it
_ALEX_SLICE_OF = {0: 1, 3: 2, 6: 3, 8: 4, 10: 5}


def _alex_slices() -> nn.ModuleDict:
    """AlexNet's convolutional trunk split after each ReLU, numbered as torchvision's ``features``."""
    conv = nn.Conv2d
    layers = [
        (0, conv(3, 64, 11, stride=4, padding=2)), (1, nn.ReLU()),
        (2, nn.MaxPool2d(3, 2)), (3, conv(64, 192, 5, padding=2)), (4, nn.ReLU()),
        (5, nn.MaxPool2d(3, 2)), (6, conv(192, 384, 3, padding=1)), (7, nn.ReLU()),
        (8, conv(384, 256, 3, padding=1)), (9, nn.ReLU()),
        (10, conv(256, 256, 3, padding=1)), (11, nn.ReLU()),
    ]
    bounds = [(0, 2), (2, 5), (5, 8), (8, 10), (10, 12)]
    return nn.ModuleDict({f"slice{k + 1}": nn.Sequential(OrderedDict((str(i), m) for i, m in layers[a:b]))
                          for k, (a, b) in enumerate(bounds)})


class _LinearHead(nn.Module):
    """LPIPS's per-layer 1×1 convolution C → 1 without bias (dropout before it, inactive in eval)."""

    def __init__(self, channels: int):
        super().__init__()
        self.model = nn.Sequential(nn.Dropout(), nn.Conv2d(channels, 1, 1, bias=False))

    def forward(self, x):
        return self.model(x)


class LPIPS(nn.Module):
    """LPIPS v0.1 with an AlexNet trunk. ``forward(x, y)``: (N, 3, H, W) in [0, 1] → (N,) distances."""

    def __init__(self):
        super().__init__()
        self.register_buffer("shift", torch.tensor(LPIPS_SHIFT).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor(LPIPS_SCALE).view(1, 3, 1, 1), persistent=False)
        self.net = _alex_slices()
        for k, c in enumerate(ALEX_CHANNELS):
            self.add_module(f"lin{k}", _LinearHead(c))
        self.eval()

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The five channel-normalised AlexNet feature maps of (N, 3, H, W) images in [0, 1]."""
        if min(x.shape[-2:]) < LPIPS_MIN_SIDE:
            raise SandwarpError(f"LPIPS needs images of at least {LPIPS_MIN_SIDE} px a side, got {tuple(x.shape[-2:])}")
        h = ((2.0 * x - 1.0) - self.shift) / self.scale
        out = []
        for k in range(1, 6):
            h = self.net[f"slice{k}"](h)
            out.append(h / (torch.sqrt((h * h).sum(1, keepdim=True)) + 1e-10))
        return out

    def compare(self, fx: list[torch.Tensor], fy: list[torch.Tensor]) -> torch.Tensor:
        """(N,) LPIPS from two lists of normalised features (broadcasting over N)."""
        total = 0.0
        for k, (a, b) in enumerate(zip(fx, fy)):
            total = total + getattr(self, f"lin{k}")((a - b) ** 2).mean(dim=(1, 2, 3))
        return total

    @torch.no_grad()
    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self.compare(self.features(x), self.features(y))

    @torch.no_grad()
    def distance(self, generated: np.ndarray, reference: np.ndarray) -> float:
        """LPIPS between two (H, W, 3) images (uint8 or float [0, 1]) of the same size."""
        if np.shape(generated) != np.shape(reference):
            raise SandwarpError(f"images differ in size: {np.shape(generated)} vs {np.shape(reference)}")
        device = self.shift.device
        return float(self(to_nchw(generated, device), to_nchw(reference, device))[0])

    def against(self, final: np.ndarray) -> Callable[[np.ndarray], float]:
        """frame ↦ LPIPS(frame, final), with the final frame's features computed once."""
        device = self.shift.device
        with torch.no_grad():
            f_final = self.features(to_nchw(final, device))

        @torch.no_grad()
        def to_final(frame: np.ndarray) -> float:
            return float(self.compare(self.features(to_nchw(frame, device)), f_final)[0])

        return to_final


def _lpips_canonical_key(key: str) -> str | None:
    """Map an accepted LPIPS/torchvision key to this module's key (None: ignored entry)."""
    if key.startswith(("lins.", "scaling_layer.", "classifier.")):
        return None
    if key.startswith("features."):
        _, index, param = key.split(".", 2)
        if index.isdigit() and int(index) in _ALEX_SLICE_OF:
            return f"net.slice{_ALEX_SLICE_OF[int(index)]}.{index}.{param}"
    if key.startswith("lin") and ".model.0." in key:  # heads saved without dropout
        return key.replace(".model.0.", ".model.1.")
    return key


def load_lpips(path: str | os.PathLike, device: str | torch.device = "cpu") -> LPIPS:
    """An ``LPIPS`` network with the weights of ``path`` on ``device`` (see the module docstring).

    Raises:
        SandwarpError: unreadable file, missing or unexpected entries, a tensor of the wrong shape.
    """
    raw = read_state_dict(path, "LPIPS")
    weights = {}
    for key, tensor in raw.items():
        canonical = _lpips_canonical_key(key)
        if canonical is not None:
            weights[canonical] = tensor
    net = LPIPS()
    load_into(net, weights, path, "LPIPS")
    if any((getattr(net, f"lin{k}").model[1].weight < 0).any() for k in range(5)):
        raise SandwarpError(f"LPIPS weights {path}: linear heads must be non-negative (not LPIPS heads?)")
    return net.to(device).eval()


# ---------------------------------------------------------------------------------------------
# InceptionV3 pool features

INCEPTION_SIZE = 299
INCEPTION_FEATURES = 2048
TF_FID_CLASSES = 1008


class _ConvBN(nn.Module):
    """Convolution without bias, batch norm (ε = 1e-3), ReLU."""

    def __init__(self, cin: int, cout: int, kernel, stride=1, padding=0):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel, stride=stride, padding=padding, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=0.001)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


def _chain(x, *convs):
    for c in convs:
        x = c(x)
    return x


class _Block(nn.Module):
    """Common base: how the pooled branch pools (``tf_pool``: TensorFlow's padding-free average)."""

    def __init__(self, tf_pool: bool):
        super().__init__()
        self.tf_pool = tf_pool

    def avg3(self, x):
        return F.avg_pool2d(x, 3, stride=1, padding=1, count_include_pad=not self.tf_pool)


class _MixedA(_Block):  # 35×35: 1×1, 5×5, double 3×3, pool
    def __init__(self, cin, pool_features, tf_pool):
        super().__init__(tf_pool)
        self.branch1x1 = _ConvBN(cin, 64, 1)
        self.branch5x5_1, self.branch5x5_2 = _ConvBN(cin, 48, 1), _ConvBN(48, 64, 5, padding=2)
        self.branch3x3dbl_1 = _ConvBN(cin, 64, 1)
        self.branch3x3dbl_2 = _ConvBN(64, 96, 3, padding=1)
        self.branch3x3dbl_3 = _ConvBN(96, 96, 3, padding=1)
        self.branch_pool = _ConvBN(cin, pool_features, 1)

    def forward(self, x):
        return torch.cat([self.branch1x1(x), _chain(x, self.branch5x5_1, self.branch5x5_2),
                          _chain(x, self.branch3x3dbl_1, self.branch3x3dbl_2, self.branch3x3dbl_3),
                          self.branch_pool(self.avg3(x))], 1)


class _MixedB(_Block):  # 35 → 17 reduction
    def __init__(self, cin):
        super().__init__(False)
        self.branch3x3 = _ConvBN(cin, 384, 3, stride=2)
        self.branch3x3dbl_1 = _ConvBN(cin, 64, 1)
        self.branch3x3dbl_2 = _ConvBN(64, 96, 3, padding=1)
        self.branch3x3dbl_3 = _ConvBN(96, 96, 3, stride=2)

    def forward(self, x):
        return torch.cat([self.branch3x3(x),
                          _chain(x, self.branch3x3dbl_1, self.branch3x3dbl_2, self.branch3x3dbl_3),
                          F.max_pool2d(x, 3, stride=2)], 1)


class _MixedC(_Block):  # 17×17: factorised 7×7
    def __init__(self, cin, c7, tf_pool):
        super().__init__(tf_pool)
        row, col = dict(kernel=(1, 7), padding=(0, 3)), dict(kernel=(7, 1), padding=(3, 0))
        self.branch1x1 = _ConvBN(cin, 192, 1)
        self.branch7x7_1 = _ConvBN(cin, c7, 1)
        self.branch7x7_2 = _ConvBN(c7, c7, **row)
        self.branch7x7_3 = _ConvBN(c7, 192, **col)
        self.branch7x7dbl_1 = _ConvBN(cin, c7, 1)
        self.branch7x7dbl_2 = _ConvBN(c7, c7, **col)
        self.branch7x7dbl_3 = _ConvBN(c7, c7, **row)
        self.branch7x7dbl_4 = _ConvBN(c7, c7, **col)
        self.branch7x7dbl_5 = _ConvBN(c7, 192, **row)
        self.branch_pool = _ConvBN(cin, 192, 1)

    def forward(self, x):
        return torch.cat([self.branch1x1(x),
                          _chain(x, self.branch7x7_1, self.branch7x7_2, self.branch7x7_3),
                          _chain(x, self.branch7x7dbl_1, self.branch7x7dbl_2, self.branch7x7dbl_3,
                                 self.branch7x7dbl_4, self.branch7x7dbl_5),
                          self.branch_pool(self.avg3(x))], 1)


class _MixedD(_Block):  # 17 → 8 reduction
    def __init__(self, cin):
        super().__init__(False)
        self.branch3x3_1, self.branch3x3_2 = _ConvBN(cin, 192, 1), _ConvBN(192, 320, 3, stride=2)
        self.branch7x7x3_1 = _ConvBN(cin, 192, 1)
        self.branch7x7x3_2 = _ConvBN(192, 192, (1, 7), padding=(0, 3))
        self.branch7x7x3_3 = _ConvBN(192, 192, (7, 1), padding=(3, 0))
        self.branch7x7x3_4 = _ConvBN(192, 192, 3, stride=2)

    def forward(self, x):
        return torch.cat([_chain(x, self.branch3x3_1, self.branch3x3_2),
                          _chain(x, self.branch7x7x3_1, self.branch7x7x3_2, self.branch7x7x3_3,
                                 self.branch7x7x3_4),
                          F.max_pool2d(x, 3, stride=2)], 1)


class _MixedE(_Block):  # 8×8: split 3×3 branches; ``max_pool`` for the TF network's last block
    def __init__(self, cin, tf_pool, max_pool=False):
        super().__init__(tf_pool)
        self.max_pool = max_pool
        self.branch1x1 = _ConvBN(cin, 320, 1)
        self.branch3x3_1 = _ConvBN(cin, 384, 1)
        self.branch3x3_2a = _ConvBN(384, 384, (1, 3), padding=(0, 1))
        self.branch3x3_2b = _ConvBN(384, 384, (3, 1), padding=(1, 0))
        self.branch3x3dbl_1 = _ConvBN(cin, 448, 1)
        self.branch3x3dbl_2 = _ConvBN(448, 384, 3, padding=1)
        self.branch3x3dbl_3a = _ConvBN(384, 384, (1, 3), padding=(0, 1))
        self.branch3x3dbl_3b = _ConvBN(384, 384, (3, 1), padding=(1, 0))
        self.branch_pool = _ConvBN(cin, 192, 1)

    def forward(self, x):
        a = self.branch3x3_1(x)
        b = _chain(x, self.branch3x3dbl_1, self.branch3x3dbl_2)
        pooled = F.max_pool2d(x, 3, stride=1, padding=1) if self.max_pool else self.avg3(x)
        return torch.cat([self.branch1x1(x),
                          self.branch3x3_2a(a), self.branch3x3_2b(a),
                          self.branch3x3dbl_3a(b), self.branch3x3dbl_3b(b),
                          self.branch_pool(pooled)], 1)


class InceptionFeatures(nn.Module):
    """InceptionV3 up to the 2048-d average pool. ``forward``: (N, 3, H, W) in [0, 1] → (N, 2048).

    ``tf_fid=True`` pools as the TensorFlow FID network (see the module docstring).
    """

    def __init__(self, tf_fid: bool = False):
        super().__init__()
        self.tf_fid = tf_fid
        self.Conv2d_1a_3x3 = _ConvBN(3, 32, 3, stride=2)
        self.Conv2d_2a_3x3 = _ConvBN(32, 32, 3)
        self.Conv2d_2b_3x3 = _ConvBN(32, 64, 3, padding=1)
        self.Conv2d_3b_1x1 = _ConvBN(64, 80, 1)
        self.Conv2d_4a_3x3 = _ConvBN(80, 192, 3)
        self.Mixed_5b = _MixedA(192, 32, tf_fid)
        self.Mixed_5c = _MixedA(256, 64, tf_fid)
        self.Mixed_5d = _MixedA(288, 64, tf_fid)
        self.Mixed_6a = _MixedB(288)
        self.Mixed_6b = _MixedC(768, 128, tf_fid)
        self.Mixed_6c = _MixedC(768, 160, tf_fid)
        self.Mixed_6d = _MixedC(768, 160, tf_fid)
        self.Mixed_6e = _MixedC(768, 192, tf_fid)
        self.Mixed_7a = _MixedD(768)
        self.Mixed_7b = _MixedE(1280, tf_fid)
        self.Mixed_7c = _MixedE(2048, tf_fid, max_pool=tf_fid)
        self.eval()

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=(INCEPTION_SIZE, INCEPTION_SIZE), mode="bilinear", align_corners=False)
        x = 2.0 * x - 1.0
        x = _chain(x, self.Conv2d_1a_3x3, self.Conv2d_2a_3x3, self.Conv2d_2b_3x3)
        x = F.max_pool2d(x, 3, stride=2)
        x = _chain(x, self.Conv2d_3b_1x1, self.Conv2d_4a_3x3)
        x = F.max_pool2d(x, 3, stride=2)
        x = _chain(x, self.Mixed_5b, self.Mixed_5c, self.Mixed_5d, self.Mixed_6a, self.Mixed_6b,
                   self.Mixed_6c, self.Mixed_6d, self.Mixed_6e, self.Mixed_7a, self.Mixed_7b, self.Mixed_7c)
        return x.mean(dim=(2, 3))

    @torch.no_grad()
    def embed(self, images: np.ndarray | Sequence[np.ndarray], batch: int = 16,
              progress: Callable | None = None) -> np.ndarray:
        """(N, 2048) float64 pool features of (N, H, W, 3) images (uint8 or float [0, 1]).

        ``progress`` optionally wraps the iterator over batch starts (e.g. a tqdm factory).
        """
        device = next(self.parameters()).device
        images = np.asarray(images)
        if images.ndim == 3:
            images = images[None]
        starts = range(0, len(images), batch)
        chunks = [self(to_nchw(images[i:i + batch], device)).double().cpu().numpy()
                  for i in (progress(starts) if progress is not None else starts)]
        return np.concatenate(chunks) if chunks else np.zeros((0, INCEPTION_FEATURES))


def load_inception(path: str | os.PathLike, device: str | torch.device = "cpu") -> InceptionFeatures:
    """``InceptionFeatures`` with the weights of ``path`` on ``device`` (see the module docstring).

    Raises:
        SandwarpError: unreadable file, missing or unexpected entries, a tensor of the wrong shape.
    """
    raw = read_state_dict(path, "Inception")
    fc = raw.get("fc.weight")
    if fc is not None and (fc.ndim != 2 or fc.shape[1] != INCEPTION_FEATURES):
        raise SandwarpError(f"Inception weights {path}: fc.weight has shape {tuple(fc.shape)}, "
                            f"expected (classes, {INCEPTION_FEATURES})")
    tf_fid = fc is not None and fc.shape[0] == TF_FID_CLASSES
    weights = {k: v for k, v in raw.items() if not k.startswith(("AuxLogits.", "fc."))}
    net = InceptionFeatures(tf_fid=tf_fid)
    load_into(net, weights, path, "Inception", optional=lambda k: k.endswith("num_batches_tracked"))
    return net.to(device).eval()


# ---------------------------------------------------------------------------------------------
# Fréchet distance


def feature_statistics(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and unbiased covariance (D, D) of (N, D) features, N ≥ 2."""
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[0] < 2:
        raise SandwarpError(f"FID needs at least 2 feature vectors, got shape {f.shape}")
    return f.mean(0), np.cov(f, rowvar=False)


def _psd_sqrt(m: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh((m + m.T) / 2.0)
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray) -> float:
    """‖μ1 − μ2‖² + tr(Σ1 + Σ2 − 2 (Σ1 Σ2)^½) between two Gaussians.

    tr (Σ1 Σ2)^½ is computed as Σ √λ of the symmetric PSD matrix Σ1^½ Σ2 Σ1^½ (same eigenvalues),
    so singular covariances are handled without complex round-off.
    """
    root1 = _psd_sqrt(sigma1)
    cross = np.linalg.eigvalsh(root1 @ sigma2 @ root1)
    trace_sqrt = float(np.sqrt(np.clip(cross, 0.0, None)).sum())
    diff = np.asarray(mu1, dtype=np.float64) - np.asarray(mu2, dtype=np.float64)
    return float(max(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2.0 * trace_sqrt, 0.0))


def fid(features_a: np.ndarray, features_b: np.ndarray) -> float:
    """FID between two sets of (N, 2048) Inception features (e.g. from ``InceptionFeatures.embed``)."""
    return frechet_distance(*feature_statistics(features_a), *feature_statistics(features_b))


def image_patches(image: np.ndarray, patch: int | None = None, stride: int | None = None) -> np.ndarray:
    """(M, p, p, 3) square crops of an (H, W, 3) image: side ``patch`` (default ¼ of the shorter
    side), step ``stride`` (default half a crop), row-major from the top-left corner."""
    h, w = image.shape[:2]
    patch = patch or max(1, min(h, w) // 4)
    stride = stride or max(1, patch // 2)
    if patch > min(h, w):
        raise SandwarpError(f"patch of {patch} px does not fit a {h}x{w} image")
    return np.stack([image[y:y + patch, x:x + patch]
                     for y in range(0, h - patch + 1, stride) for x in range(0, w - patch + 1, stride)])


def patch_fid(generated: np.ndarray, reference: np.ndarray, net: InceptionFeatures,
              progress: Callable | None = None) -> float:
    """FID between the crops (``image_patches`` defaults) of two images of the same size."""
    if np.shape(generated) != np.shape(reference):
        raise SandwarpError(f"images differ in size: {np.shape(generated)} vs {np.shape(reference)}")
    crops = np.concatenate([image_patches(generated), image_patches(reference)])
    features = net.embed(crops, batch=8, progress=progress)
    return fid(features[:len(crops) // 2], features[len(crops) // 2:])
