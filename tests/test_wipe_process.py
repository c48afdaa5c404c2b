"""Wipes in the drawing process: drawn after the sand they cut into, shown as sand taken away along
their path, and the process ends on the fitted picture C = max(b − c·max(D − W, 0), 0)."""

import numpy as np
import torch

from sandwarp.order import drawing_order, wipes_follow_deposits
from sandwarp.splat import composite, splat_density
from sandwarp.strokes import Strokes
from sandwarp.video import process_frames, schedule_from_order


def dark_field_with_light_lines(h=48, w=64) -> Strokes:
    """Broad deposits covering the canvas in rows, then three thin horizontal wipes across them."""
    curves, scales, opacity, kind = [], [], [], []
    for row in range(6):
        for col in range(4):
            xs = col * 16 + 4 + 4 * np.arange(3)
            curves.append([[x, row * 8 + 4] for x in xs])
            scales.append([5.0, 5.0])
            opacity.append(0.15)
            kind.append(0)
    for y in (12.0, 24.0, 36.0):
        xs = 6 + 4 * np.arange(13)
        curves.append([[x, y] for x in xs])
        scales.append([2.5, 1.0])
        opacity.append(1.0)
        kind.append(1)
    return Strokes.from_curves(curves, scales, opacity, h, w, kind=kind, order=np.arange(len(kind))[::-1],
                               absorption=np.full(3, 0.8))


def fitted_picture(s: Strokes) -> np.ndarray:
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a))  # noqa: E731
    density = splat_density(t(s.means), t(s.angles), t(s.scales), t(s.opacity), t(s.offsets), s.height, s.width,
                            kind=t(s.kind.astype(np.int32)))
    return composite(density, t(s.background), t(s.absorption)).numpy()


def test_wipes_are_drawn_last_where_they_cut_and_the_process_ends_on_the_picture():
    s = dark_field_with_light_lines()
    assert not wipes_follow_deposits(s)  # reversed order: the wipes come first
    s = s.with_order(drawing_order(s))
    assert wipes_follow_deposits(s)
    schedule = schedule_from_order(s)
    frames = list(process_frames(s, schedule, 40))
    picture = fitted_picture(s)
    assert np.abs(frames[-1] - picture).max() < 2e-3
    line = frames[-1][24, 8:56].mean()
    assert line > frames[-1][28, 8:56].mean() + 0.2  # a light line cut into dark sand

    # the middle wipe (y = 24 px, drawn left to right) lights its path progressively
    middle = np.flatnonzero(s.kind == 1)[1]
    start, end = schedule[middle]
    n_frames = 201
    f_mid = int(round(0.5 * (start + end) * (n_frames - 1)))
    frame = list(process_frames(s, schedule, n_frames))[f_mid]
    t = f_mid / (n_frames - 1)
    assert start < t < end
    left, right = frame[24, 8:20].mean(), frame[24, 40:52].mean()
    assert left > right + 0.2, (left, right)
    assert abs(right - frames[-1][28, 40:52].mean()) < 0.1  # not yet wiped: still the dark field


def test_physical_process_wipes_the_lines_into_the_poured_sand():
    from sandwarp.metrics.image import psnr
    from sandwarp.physics.pour_process import PourStats, physical_process_frames

    s = dark_field_with_light_lines()
    s = s.with_order(drawing_order(s))
    no_wipes = Strokes(**{**s.__dict__, "kind": np.zeros_like(s.kind)})
    stats = PourStats()
    frames = list(physical_process_frames(s, frames=4, progress=False, stats=stats))
    picture = fitted_picture(s)
    last = frames[-1]
    line, field = last[22:26, 10:54].mean(), last[28:33, 10:54].mean()
    assert line > field + 0.15, (line, field)  # the finger cleared the line down to the light table
    # the wipes are what lit it: the same sand without them stays dark there
    unwiped = list(physical_process_frames(no_wipes.with_order(s.order), frames=2, progress=False))[-1]
    assert line > unwiped[22:26, 10:54].mean() + 0.15
    assert psnr(last, picture) > psnr(unwiped, picture) + 2.0
    assert stats.particles > 0 and stats.steps > 0


def test_lift_keeps_the_wipes_as_edits_that_simulate_replays():
    from sandwarp.physics.lift import lift_strokes
    from sandwarp.physics.particles import load_particles, save_particles
    from sandwarp.physics.wipes import lifted_wipes

    s = dark_field_with_light_lines()
    s = s.with_order(drawing_order(s))
    particles = lift_strokes(s, budget=4000)
    assert particles.stroke.size and np.all(s.kind[particles.stroke] == 0)  # wipes lay no sand
    wipes = lifted_wipes(particles)
    assert len(wipes) == s.n_wipes
    starts = [a.start for a in wipes]
    assert starts == sorted(starts) and starts[0] == 0.0
    for a, i in zip(wipes, np.flatnonzero(s.kind == 1)[np.argsort(s.order[s.kind == 1])]):
        np.testing.assert_allclose(a.path, s.means[s.offsets[i]:s.offsets[i + 1]])
        assert a.strength == 1.0 and a.depth > 0
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        save_particles(os.path.join(d, "p.npz"), particles)
        again = lifted_wipes(load_particles(os.path.join(d, "p.npz")))
    assert [a.start for a in again] == starts


def test_wipe_removal_keeps_the_optical_depth_of_the_2d_colour(device):
    """Particles under one wipe kernel on uniform deposits D keep, in expectation, the share
    τ(max(D − w, 0)) / τ(D) of the column (τ the RGB mean of −ln(C/b)), so the top view keeps the
    2D colour; where the wipe takes more than D they all go, where D stays black none does."""
    import warp as wp

    from sandwarp.physics.render import SATURATION
    from sandwarp.physics.wipes import WipeRemoval

    class Solver:  # the arrays ``WipeRemoval.apply`` reads from a solver
        def __init__(self, positions):
            self.device, self.capacity = device, len(positions)
            self.x = wp.array(positions.astype(np.float32), dtype=wp.vec3, device=device)
            self.vol = wp.ones(len(positions), dtype=float, device=device)
            self.n_active_dev = wp.array([len(positions)], dtype=wp.int32, device=device)

    b, c = np.array([1.0, 0.9, 0.8]), np.array([0.8, 0.8, 0.7])
    wipe = Strokes.from_curves([[[4.0, 4.0]]], (40.0, 40.0), 0.5, 8, 8, kind=1, background=b, absorption=c)
    rng = np.random.default_rng(0)
    n = 40_000
    positions = np.concatenate([rng.uniform(3.9, 4.1, (n, 2)), np.zeros((n, 1))], axis=1) * 1e-3  # 1 mm a px
    g = 0.5 * (np.exp(-0.5 * 0.0) - np.exp(-4.5)) / (1 - np.exp(-4.5))  # the kernel's density at its centre

    def tau(density):
        colour = np.maximum(np.maximum(b - c * density, 0.0), SATURATION * b)
        return float(np.mean(-np.log(colour / b)))

    for d, expected in ((0.8, tau(0.8 - g) / tau(0.8)), (0.3, 0.0), (3.0, 1.0)):
        solver = Solver(positions)
        removal = WipeRemoval(wipe, np.array([[0.0, 1.0]]), np.full((8, 8), d, np.float32), 1e-3, seed=1)
        assert removal.stop_times(0.0, 2.0) == [1.0]
        removal.apply(solver, 0.0, 1.0, 0)
        kept = float(np.mean(solver.vol.numpy() > 0))
        assert abs(kept - expected) < 0.01, (d, kept, expected)
        assert removal.removed == n - int(np.sum(solver.vol.numpy() > 0))
