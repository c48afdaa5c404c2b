"""Fast versions of the laboratory validations in ``examples/validation`` (CPU, coarse grids).

Each test runs the same set-up as its script at the script's ``--fast`` resolution and asserts the
property the laboratory law gives, with the bound that holds at that resolution; the full figures
(default and refined resolution) come from the scripts themselves.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "validation"))

import angle_of_repose  # noqa: E402
import column_collapse  # noqa: E402
import common  # noqa: E402
import incline  # noqa: E402
import smear  # noqa: E402

from sandwarp.physics.config import ROUGH_FLOOR  # noqa: E402


def test_a_flowing_layer_stops_at_the_friction_angle():
    """Pouliquen 1999: a sheared layer on a rough incline slows below θ = φ and runs on above it."""
    phi = 32.0
    v1, v2 = incline.layer_speed_change(phi - 2.5, phi, incline.FAST_CELLS)
    assert v2 < 0.97 * v1, (v1, v2)
    v1, v2 = incline.layer_speed_change(phi + 2.5, phi, incline.FAST_CELLS)
    assert v2 > 1.03 * v1, (v1, v2)


def test_a_short_column_keeps_its_top_and_spreads_along_the_channel():
    """Lube et al. 2005, a = 1 < 1.15: the top is not reached (H∞ = H0) and the sand runs out along the channel."""
    r = column_collapse.collapse(1.0, column_collapse.FAST_CELLS)
    assert r["height_error"] == pytest.approx(0.0, abs=0.1)
    assert 0.5 * r["runout_law"] < r["runout"] < 1.2 * r["runout_law"]
    assert r["max_speed_m_s"] < 5e-3 and r["particles"] == 6 * 6 * 2 * 8
    assert 20.0 < r["deposit_slope_deg"] < 34.0  # never steeper than the sand's friction angle (+2°)
    toe = r["runout_at_thickness"]  # the thicker the deposit, the nearer the wall; none beyond the front
    bin_over_l0 = r["dx_m"] / common.PPC / r["L0_m"]
    assert r["runout"] + bin_over_l0 >= toe["1 mm"] >= toe["2 mm"] >= toe["3 mm"] > 0.0


def test_a_tall_column_runs_out_shorter_with_the_friction_rise_of_fast_flows():
    """μ(I): the fast flow of a collapsing a = 3 column meets more friction than the quasi-static tan φ.

    At this coarse size the runout is 7.5 % shorter with the default rise than without (2.80 and
    3.03 L0); the slow a = 1 collapse runs out nearly the same (0.78 L0 both)."""
    rate_independent = column_collapse.collapse(3.0, column_collapse.FAST_CELLS, friction_rise=0.0)
    rising = column_collapse.collapse(3.0, column_collapse.FAST_CELLS)
    assert rising["friction_rise"] > 0.0 and rising["runout"] < 0.95 * rate_independent["runout"]


@pytest.mark.xfail(strict=True, reason="the failed face runs on and stands at 28.4 degrees, 3.6 under phi = 32, at "
                   "the default step (cfl 0.8); at cfl 0.4, whose transfers damp the flow twice as often, 30.0")
def test_a_steep_face_collapses_to_the_friction_angle():
    """A face far steeper than φ fails and the deposit stands at the angle of repose (within 2°).

    On the rough base it stands at 28.4° for φ = 32° at the default step (cfl 0.8), and stood at
    30.0° at cfl 0.4 (29.9° without the μ(I) rise, 31.9° on the old rough base that held its nodes
    still; ``examples/validation/FINDINGS.md``): a draining flank stands under φ, the open point of the sand.
    """
    phi, dx = 32.0, 0.0025
    spacing = dx / common.PPC
    height, run = 8 * dx, 8 * dx / math.tan(math.radians(60.0))
    length = math.ceil((4 * dx + run) / dx + 10) * dx
    x = common.lattice((0.0, 0.0, 0.0), (length, 2 * dx, height), spacing)
    x = x[x[:, 2] < np.where(x[:, 0] < 4 * dx, height, height - (x[:, 0] - 4 * dx) * math.tan(math.radians(60.0)))]
    from sandwarp.physics.solver import MPMSolver

    sol = MPMSolver(common.sand(x, spacing, common.channel(length, 2 * dx, 1.3 * height + 3 * dx, dx),
                                common.material(phi)), common.config(ROUGH_FLOOR), "cpu")
    common.run_to_rest(sol, 0.15, 0.8, speed=2e-3)
    xp = sol.positions()
    centres, top = common.top_surface(xp[:, 0], xp[:, 2], np.arange(0.0, length, spacing), spacing)
    assert common.flank_slope(centres, top) == pytest.approx(phi, abs=2.0)


def test_a_finger_clears_a_trough_and_heaps_the_sand_beside_it():
    r = smear.smear(2.0, 2.0, smear.FAST_DX, smear.FAST_LAYER_CELLS)
    assert r["trough_depth"] > 0.8
    assert r["heap_height"] > 1.15
    assert r["sand_kept"] == pytest.approx(1.0, abs=1e-6)
    # between the finger's pressed core and the finger with its walls slumped to the angle of repose
    assert 0.5 * r["finger_width_m"] < r["trough_width_m"] < r["slumped_width_m"]


def test_a_poured_pile_stands_at_the_friction_angle():
    r = angle_of_repose.poured_pile(32.0, angle_of_repose.FAST_CELLS)
    assert abs(r["error_deg"]) <= angle_of_repose.TOLERANCE


def test_scripts_write_json_and_png(tmp_path):
    pytest.importorskip("matplotlib")
    import json

    assert angle_of_repose.main(["--fast", "--phis", "32", "--no-column", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "angle_of_repose_fast.json").read_text())
    pile = record["poured_piles"][0]
    # 33.4° at this coarse grid (29.3° on the old rough base, which held its nodes still);
    # the Drucker–Prager cone matched to the flows stood at 22.1°
    assert pile["phi_deg"] == 32.0 and 28.0 < pile["pile_slope_deg"] < 34.0
    assert record["all_within_tolerance"] == (abs(pile["error_deg"]) <= 2.0)
    heap = record["channel_heaps"][0]  # the plane-strain heap: recorded, not scored (23.0° at this grid)
    assert heap["phi_deg"] == 32.0 and 15.0 < heap["heap_slope_deg"] < pile["pile_slope_deg"] + 2.0
    assert (tmp_path / "angle_of_repose_fast.png").stat().st_size > 1000


def test_a_long_run_shows_a_heartbeat_on_stderr(capsys):
    """``common.Timer.beat`` prints the run's label and simulated time once its interval has passed, not before."""
    with common.Timer("collapse, a = 1", every=3600.0) as quiet:
        quiet.beat(0.25)
    with common.Timer("collapse, a = 1", every=0.0) as loud:
        loud.beat(0.25)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("  collapse, a = 1: t = 0.250 s simulated"), err
    assert quiet.seconds >= 0.0 and loud.seconds >= 0.0


def test_a_flank_is_fitted_on_the_part_of_the_surface_asked_for():
    """``common.flank_slope`` fits 20–80 % of the peak beyond it; ``within`` keeps one stretch of it, the band
    still relative to the whole peak (the collapsed columns' surface behind and beyond the gate)."""
    r = np.linspace(0.0, 2.0, 201)
    knee = 1.0  # 20° from the peak to the knee, 40° beyond it
    top = np.where(r < knee, 1.0 - math.tan(math.radians(20.0)) * r,
                   1.0 - math.tan(math.radians(20.0)) * knee - math.tan(math.radians(40.0)) * (r - knee))
    top = np.maximum(top, 0.0)
    assert common.flank_slope(r, top, within=(0.0, knee)) == pytest.approx(20.0, abs=1e-6)
    assert common.flank_slope(r, top, within=(knee, math.inf)) == pytest.approx(40.0, abs=1e-6)
    assert 20.0 < common.flank_slope(r, top) < 40.0
    assert math.isnan(common.flank_slope(r, top, within=(5.0, 6.0)))  # nothing there


class _Sand:
    """The four solver members ``common.ParticleMaps`` reads: n_active, positions(), stress, vcorr."""

    class _Host:
        def __init__(self, a):
            self.a = a

        def numpy(self):
            return self.a

    def __init__(self, n: int, separated: int):
        self.n_active = n
        self._x = np.random.default_rng(0).random((n, 3))
        self.stress = self._Host(np.tile(-100.0 * np.eye(3), (n, 1, 1)))  # 100 Pa of pressure
        self.vcorr = self._Host(np.r_[np.full(separated, 0.01), np.zeros(n - separated)])

    def positions(self):
        return self._x


def test_particle_maps_keep_a_bounded_record_spread_over_the_whole_run():
    """``common.ParticleMaps`` snapshots once a period, thins itself to stay under its cap, and draws the separated sand."""
    pytest.importorskip("matplotlib")
    maps = common.ParticleMaps(0.01)
    sand = _Sand(50, separated=10)
    maps.record(sand, 0.0)
    maps.record(sand, 0.005)  # within the period: not kept
    assert len(maps.snapshots) == 1
    for k in range(1, 1000):
        maps.record(sand, 0.01 * k)
    assert len(maps.snapshots) < common.ParticleMaps.MAX_SNAPSHOTS and maps.period > 0.01
    times = [s[0] for s in maps.snapshots]
    assert times[0] == 0.0 and times[-1] > 0.5 * 9.99  # the early and the late run both kept
    t, x, z, pressure, separated = maps.snapshots[-1]
    assert np.allclose(pressure, 100.0) and separated.sum() == 10 and x.shape == z.shape == (50,)
    full = common.ParticleMaps(1.0)
    for k in range(common.ParticleMaps.MAX_SNAPSHOTS):  # the snapshot that fills it (a deposit at rest) stays
        full.record(sand, float(k), force=True)
    assert len(full.snapshots) < common.ParticleMaps.MAX_SNAPSHOTS
    assert full.snapshots[0][0] == 0.0 and full.snapshots[-1][0] == common.ParticleMaps.MAX_SNAPSHOTS - 1
    fig = maps.figure(0.1, "test", "L0", marks=(1.0,))
    assert len([ax for ax in fig.axes if ax.get_visible()]) == common.ParticleMaps.PANELS + 1  # and the colour bar
    with pytest.raises(ValueError):
        common.ParticleMaps(0.01).figure(0.1, "nothing")
    with pytest.raises(ValueError):
        common.ParticleMaps(0.0)


def test_column_collapse_draws_its_particle_maps(tmp_path):
    """``column_collapse.py --maps`` writes one figure of the particles through each column's collapse."""
    pytest.importorskip("matplotlib")
    assert column_collapse.main(["--fast", "--aspects", "1", "--maps", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "column_collapse_maps_a1_fast.png").stat().st_size > 10000
    assert (tmp_path / "column_collapse_fast.json").exists()
