"""Wipes in the drawing process: drawn after the sand they cut into, shown as sand taken away along
their path, and the process ends on the fitted picture C = max(b − c·max(D − W, 0), 0)."""

import dataclasses

import numpy as np
import pytest
import torch

from sandwarp.errors import SandwarpError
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
    with pytest.raises(SandwarpError, match="footprint"):
        next(physical_process_frames(s, frames=2, progress=False, footprint=0.0))


def test_the_wipe_phase_skips_the_steps_of_sleeping_sand_and_shows_what_stepping_would(monkeypatch):
    """Once the poured sand is all asleep and nothing can wake it, the drawing process takes the wipes'
    stops without stepping (``EditRunner.run_to``'s static); the frames are those of the stepped run."""
    from sandwarp.physics import pour_process
    from sandwarp.physics.pour_process import PourStats, physical_process_frames
    from sandwarp.physics.runner import EditRunner

    s = dark_field_with_light_lines()
    s = s.with_order(drawing_order(s))
    skipped, stepped = PourStats(), PourStats()
    fast = list(physical_process_frames(s, frames=8, budget=6000, progress=False, stats=skipped))
    run_to = EditRunner.run_to
    monkeypatch.setattr(pour_process.EditRunner, "run_to",
                        lambda self, t, should_pause=None, progress=None, static=False:
                        run_to(self, t, should_pause, progress, False))
    slow = list(physical_process_frames(s, frames=8, budget=6000, progress=False, stats=stepped))
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)
    assert skipped.steps < 0.8 * stepped.steps, (skipped.steps, stepped.steps)
    assert fast[-1][23:26, 10:54].mean() > fast[-1][28:33, 10:54].mean() + 0.15  # the lines were still wiped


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


def test_a_wipe_that_runs_past_the_picture_edge_is_kept_as_a_finger_along_the_edge():
    """A fitted wipe's kernels may lie off the canvas: its smear is clamped to the canvas, so that
    ``simulate`` replays it (it used to stop ``sandwarp run --physics`` with "path leaves the canvas")."""
    from sandwarp.physics.edits import parse_edits
    from sandwarp.physics.lift import lift_strokes
    from sandwarp.physics.wipes import lifted_wipes

    s = dark_field_with_light_lines()
    means = s.means.copy()
    last = np.flatnonzero(s.kind == 1)[-1]
    points = slice(s.offsets[last], s.offsets[last + 1])
    means[points, 0] += 20.0  # the line now runs 10 px past the right edge
    means[s.offsets[last], 1] = -3.0  # and its first kernel above the top
    s = dataclasses.replace(s.with_order(drawing_order(s)), means=means.astype(np.float32))
    assert means[points, 0].max() > s.width and means[points, 1].min() < 0
    wipes = lifted_wipes(lift_strokes(s, budget=4000))
    assert len(wipes) == s.n_wipes
    path = next(a.path for a in wipes if np.allclose(a.path[1:, 1], means[points, 1][1:]))
    inside = (means[points, 0] <= s.width) & (means[points, 1] >= 0)
    np.testing.assert_allclose(path[inside], means[points][inside])  # kept where it was on the canvas
    assert path[:, 0].max() == s.width and path[:, 1].min() == 0.0
    # a file lifted before the paths were clamped is still read, its path clamped on reading
    particles = lift_strokes(s, budget=4000)
    old = particles.meta["wipes"]
    for action, i in zip(old["actions"], np.flatnonzero(s.kind == 1)[np.argsort(s.order[s.kind == 1])]):
        action["path"] = s.means[s.offsets[i]:s.offsets[i + 1]].astype(float).tolist()
    assert any(p[0] > s.width for a in old["actions"] for p in a["path"])
    again = lifted_wipes(particles)
    assert max(a.path[:, 0].max() for a in again) == s.width
    with pytest.raises(SandwarpError, match="leaves the"):  # a user's edits.json is still held to the canvas
        parse_edits(old, (s.height, s.width))


def test_wipe_removal_plan_lifts_the_sand_whose_footprint_reaches_into_the_lines(device):
    """The planned removal takes the sand under the wipes and the sand beside them whose footprint
    reaches into the light lines, so the top view of what stays is the 2D wiped picture; a plan
    without its Richardson–Lucy steps (the footprint mean of the kept share at each particle) leaves
    a haze over the lines.  Each lifted particle goes with the wipe kernel nearest to it."""
    from dataclasses import replace

    import sandwarp.physics.wipes as wipes
    from sandwarp.metrics.image import psnr
    from sandwarp.physics.lift import lift_strokes
    from sandwarp.physics.render import footprint_sigma, render_top

    s = dark_field_with_light_lines()
    s = s.with_order(drawing_order(s))
    p = lift_strokes(s, budget=20_000, device=device)
    sigma = footprint_sigma(p.positions, p.domain.image_size, p.domain.world_per_pixel)
    picture = fitted_picture(s)
    depths = wipes.wipe_depths(s, device)

    def wiped(plan):
        kept = replace(p, volumes=np.where(plan < 0, p.volumes, 0.0).astype(np.float32))
        return render_top(kept, device, sigma)

    plan = wipes.plan_wipe_removal(s, p, depths, sigma, device, seed=0)
    top = wiped(plan)
    assert psnr(top, picture) > 27.0
    assert abs(top[23:26, 10:54].mean() - picture[23:26, 10:54].mean()) < 0.04  # the middle line is light
    assert abs(top[28:33, 10:54].mean() - picture[28:33, 10:54].mean()) < 0.02  # the field stays dark

    original = wipes.REMOVAL_ITERATIONS
    try:
        wipes.REMOVAL_ITERATIONS = 0
        haze = wiped(wipes.plan_wipe_removal(s, p, depths, sigma, device, seed=0))
    finally:
        wipes.REMOVAL_ITERATIONS = original
    assert psnr(top, picture) > psnr(haze, picture) + 2.0

    lifted = plan >= 0
    kernels = wipes.finger_kernels(s)
    assert lifted.any() and plan.max() < kernels.size
    px = p.positions[lifted, :2] / p.domain.world_per_pixel
    centre = s.means[kernels[plan[lifted]]]
    assert np.all(np.abs(px[:, 1] - centre[:, 1]) < 3.0 + 3.0 * sigma)  # the wipe's support and a footprint
    th = s.angles[kernels]
    sc = s.scales[s.point_stroke[kernels]]
    r = px[:, None, :] - s.means[kernels][None]
    u = (np.cos(th) * r[..., 0] + np.sin(th) * r[..., 1]) / sc[:, 0]
    v = (-np.sin(th) * r[..., 0] + np.cos(th) * r[..., 1]) / sc[:, 1]
    q = u * u + v * v
    np.testing.assert_allclose(q[np.arange(len(q)), plan[lifted]], q.min(axis=1), rtol=1e-4, atol=1e-4)
    # recoloured for the wipes: the staying sand shows the wiped picture, all of it the deposits'
    from sandwarp.physics.lift import wiped_extinction

    recoloured = replace(p, extinction=wiped_extinction(p, depths, lifted, sigma, device))
    from sandwarp.render import render_strokes

    deposits_picture = render_strokes(s, subset=np.flatnonzero(s.kind == 0))
    assert psnr(render_top(recoloured, device, sigma), deposits_picture) > 30.0
    kept = replace(recoloured, volumes=np.where(lifted, 0.0, p.volumes).astype(np.float32))
    assert psnr(render_top(kept, device, sigma), picture) > psnr(top, picture) + 0.5
    line_y = np.array([12.0, 24.0, 36.0])
    far = np.min(np.abs(p.positions[:, 1:2] / p.domain.world_per_pixel - line_y), axis=1) > 3.0 + 3.0 * sigma
    assert np.all(plan[far] == -1)  # sand out of reach of every wipe stays


def test_wipe_removal_lifts_each_kernels_sand_when_the_finger_passes_it(device):
    import warp as wp

    from sandwarp.physics.wipes import WipeRemoval

    class Solver:  # the arrays ``WipeRemoval.apply`` reads from a solver
        def __init__(self, n):
            self.device, self.capacity = device, n
            self.vol = wp.ones(n, dtype=float, device=device)
            self.n_active_dev = wp.array([n], dtype=wp.int32, device=device)

    wipe = Strokes.from_curves([[[2.0, 4.0], [4.0, 4.0], [6.0, 4.0]]], (1.0, 1.0), 1.0, 8, 8, kind=1)
    removal = WipeRemoval(wipe, np.array([[0.0, 3.0]]), np.array([-1, 0, 1, 2, 2, 0], np.int32))
    assert removal.stop_times(0.0, 3.0) == [1.0, 2.0, 3.0]  # the finger passes kernel k at (k + 1)/3 of 3 s
    solver = Solver(6)
    removal.apply(solver, 0.0, 1.0, 0)
    np.testing.assert_array_equal(solver.vol.numpy(), [1, 0, 1, 1, 1, 0])
    saved = removal.state()
    removal.apply(solver, 1.0, 3.0, 0)
    np.testing.assert_array_equal(solver.vol.numpy(), [1, 0, 0, 0, 0, 0])
    assert removal.removed == 5
    removal.set_state(saved)
    assert removal.removed == 2 and removal.done == 1


def test_the_wipes_are_planned_on_the_sand_where_it_landed(device):
    """The drawing process plans the wipes on the solver's sand as it lies: sand that landed 3 px from
    where it was lifted to is taken where it now lies under the lines, and recoloured there."""
    from dataclasses import replace

    from sandwarp.physics.config import SimConfig
    from sandwarp.physics.lift import lift_strokes
    from sandwarp.physics.pour_process import plan_on_the_table
    from sandwarp.physics.render import footprint_sigma
    from sandwarp.physics.solver import MPMSolver
    from sandwarp.physics.wipes import wipe_depths

    s = dark_field_with_light_lines()
    s = s.with_order(drawing_order(s))
    p = lift_strokes(s, budget=8000, device=device)
    wpp = p.domain.world_per_pixel
    landed = p.positions.copy()
    landed[:, 1] = np.clip(landed[:, 1] + 3.0 * wpp, 0.0, (s.height - 0.01) * wpp)
    solver = MPMSolver(replace(p, positions=landed), SimConfig(), device)
    sigma = footprint_sigma(p.positions, p.domain.image_size, wpp)
    by, kappa = plan_on_the_table(s, solver.to_particles(), wipe_depths(s, device), sigma, device, seed=0)
    taken = by >= 0
    assert by.shape == (p.count,) and kappa.shape == (p.count, 3) and np.isfinite(kappa).all()

    def on_a_line(y_px):
        return np.min(np.abs(y_px[:, None] - np.array([12.0, 24.0, 36.0])), axis=1) < 1.5

    where_it_lies = on_a_line(landed[taken, 1] / wpp).mean()
    where_it_was = on_a_line(p.positions[taken, 1] / wpp).mean()
    assert where_it_lies > 0.5 and where_it_lies > where_it_was + 0.3, (where_it_lies, where_it_was)
