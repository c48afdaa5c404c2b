"""Angle of repose of dry sand: a pile poured from a point, and the deposit of a collapsed column.

    python examples/validation/angle_of_repose.py [--fast] [--out DIR] [--refine 2] [--phis 25,32,40] [--flux 1]
                                                  [--release 0.03] [--no-column] [--device cpu]

Laboratory references: the fixed-funnel method (ISO 4324; Al-Hashemi & Al-Amoudi 2018, "A review
on the angle of repose of granular materials", Powder Technol. 330, 397, collect the method and
the measured angles, 30–35° for dry quartz sand) pours sand from a funnel held above a rough base
onto a growing cone and reads the slope of its flank; the collapse of a column (Lube et al. 2005,
Lajeunesse et al. 2005) leaves a deposit whose upper flank stands at the angle of repose.  The sand
of friction angle φ (``SandMaterial.friction_angle``: τ = tan φ · p in shear flows) should stand
at φ in both.

Poured pile: a funnel of radius 1.5 default cells (``FUNNEL_RADIUS``), its outlet two default cells
(``OUTLET``) above the height the cone will reach, pours at a rate whose stream leaves at half the
rest density at ``SPEED`` m/s (as ``sandwarp simulate`` pours) onto a rough base (``ROUGH_FLOOR``),
until the sand of a cone of height ``cells`` cells at slope φ has fallen; after it is at rest the
flank slope is fitted to the surface between 20 % and 80 % of the peak height, in radial bins of
half a cell.  Collapsed column: ``column_collapse.collapse`` at a = 1 (its default resolution) on
the rough base, the same fit on its deposit, twice: with the gate lifted at once (the dam break of
Lube et al.), and lifted slowly at ``RELEASE``·√(g·H0) (the hollow-cylinder method of the same
review, a container lifted off the sand slowly; Sarlin, Morize, Sauret & Gondret 2021, "Collapse
dynamics of dry granular columns: from free-fall to quasistatic flow", Phys. Rev. E 104, 064904,
find the collapse quasi-static at low release speeds, while a fast release leaves the free-fall
deposits of the laws).  Hollow cylinder: the same slow release in the method's own geometry
(``hollow_cylinder``), a round column in a smooth cylinder lifted off it, its heap fitted as the
poured pile's.

The hollow cylinder is a smooth cylinder (``MPMSolver.set_cylinder_gate``) of radius R0 = 6 cells
(3 cm) filled with sand to 2·R0 on the rough base, settled and lifted at ``RELEASE``·√(g·H0).  Heap
poured in the channel (``channel_heap``, printed and recorded, not scored): the same stream, 0.75
cells in radius, poured across the middle of the collapsed columns' channel (two cells wide, smooth
side walls: plane strain) until a heap of ``cells`` cells' height at φ has fallen.  Each collapsed
column also prints the fit ``behind the gate`` (x < L0, where sand drained away from under a
failing face) and ``beyond it`` (sand that spilled out and heaped up).

Where it stands (2-core CPU, default resolution, the default sand and step): the poured piles stand
at 24.1°, 31.5° and 40.9° for φ = 25°, 32° and 40°, within 2° at 8 and 16 cells high (on an H100,
24.1°, 30.2°, 38.3° at 16 and 23.7°, 28.6°, 34.1° at 32: not converged).  The collapsed columns
stand under φ: 20.5°, 25.8° and 30.4° with the gate lifted at once, 23.0°, 28.2° and 32.6° released
slowly, the hollow cylinders at 25.2°, 28.8° and 32.6°, the channel heaps at 20.5°, 24.6° and 36.9°;
on grids of 12 to 96 cells across they converge 3–10° under φ.  A draining flank comes to rest
stretched along its slope, with K = σ_ss/σ_nn ≈ 0.6, and the coaxial Mohr–Coulomb flow of
``kernels.plasticity`` (matched so that τ = tan φ · σ_n in a steady shear, where K = 1) holds a
slope θ with tan²θ = ((1 + K)/2)² sin²φ_MC − ((1 − K)/2)² there: 32.4° for φ = 40°.  The
measurements behind this, and every change to the model tried against it, are in ``FINDINGS.md``
next to this script."""

from __future__ import annotations

import math
import sys

import numpy as np

import column_collapse
import common
from sandwarp.physics.config import ROUGH_FLOOR
from sandwarp.physics.solver import MPMSolver

DX = 0.005  # m, the pile's default cell
CELLS = 8  # height of the expected cone in cells (default resolution)
FAST_CELLS = 4
SPEED = 0.5  # m/s, the stream's speed at the outlet
FUNNEL_RADIUS = 1.5 * DX  # m, the funnel's outlet (1.5 default cells; ``--refine`` keeps it)
OUTLET = 2 * DX  # m, the outlet's height above the top of the cone to come
RELEASE = 0.03  # the slow gate's speed over √(g·H0): the quasi-static release of Sarlin et al. 2021
HOLLOW_CELLS = 6  # the hollow cylinder's radius in cells (default resolution)
HOLLOW_FAST_CELLS = 4
HOLLOW_ASPECT = 2.0  # the height of its sand over its radius
TOLERANCE = 2.0  # degrees


def pour(label: str, dom, phi: float, floor: float, device: str, head, radius: float, speed: float, count: int,
         spacing: float, seconds: float) -> tuple[MPMSolver, float]:
    """(solver, wall seconds): pour ``count`` particles of volume spacing³ of the sand of φ (deg) into the empty
    domain ``dom`` on a base of ``floor`` friction, evenly over ``seconds`` s from a funnel of ``radius`` m
    at ``head`` (m), leaving it at ``speed`` m/s, then run the sand to rest (``label`` names the run's
    heartbeat)."""
    empty = common.sand(np.zeros((0, 3), np.float32), spacing, dom, common.material(phi))
    with common.Timer(label) as timer:
        sol = MPMSolver(empty, common.config(floor), device, capacity=count)
        batches = max(1, math.ceil(seconds / 0.025))
        emitted, t = 0, 0.0
        for b in range(batches):
            t1 = seconds * (b + 1) / batches
            n = count * (b + 1) // batches - emitted
            sol.emit_pour(head, head, t1 - t, radius, speed, n, spacing**3, (1.0, 1.0, 1.0), seed=b)
            emitted += n
            sol.advance(t1, timer.beat)
            t = t1
        common.run_to_rest(sol, seconds + 0.2, seconds + 1.5, speed=3e-3, progress=timer.beat)
    return sol, timer.seconds


def poured_pile(phi: float, cells: int = CELLS, dx: float = DX, device: str = "cpu", floor: float = ROUGH_FLOOR,
                speed: float = SPEED, flux: float = 1.0) -> dict:
    """Pour a cone of ``cells`` cells' height at slope φ (deg) from a point; its measured flank slope.

    ``flux``: the feed rate as a share of the default stream's (half the rest density at ``speed``
    through the funnel); a slower feed pours the same sand over a longer time."""
    spacing = dx / common.PPC
    height = cells * dx
    tan_phi = math.tan(math.radians(phi))
    volume = math.pi * height**3 / (3.0 * tan_phi**2)
    count = int(volume / spacing**3)
    side = math.ceil(2.8 * height / tan_phi / dx) * dx
    radius = FUNNEL_RADIUS
    rate = 0.5 * math.pi * radius**2 * speed * flux  # m³/s: the stream at half the rest density, times flux
    seconds = volume / rate
    dom = common.channel(side, side, height + 2 * OUTLET, dx)
    head = (side / 2, side / 2, height + OUTLET)
    sol, wall = pour(f"poured pile, φ = {phi:g}°, {cells} cells high", dom, phi, floor, device, head, radius, speed,
                     count, spacing, seconds)
    centres, top = common.radial_surface(sol.positions().astype(np.float64), head, spacing)
    slope = common.flank_slope(centres, top)
    return {"phi_deg": phi, "pile_slope_deg": slope, "error_deg": slope - phi, "cells_high": cells, "dx_m": dx,
            "flux": flux, "feed_m3_s": rate,
            "peak_m": float(top.max()), "particles": count, "pour_s": seconds, "steps": sol.steps,
            "max_speed_m_s": float(np.abs(sol.velocities()).max()), "wall_s": wall,
            "profile": {"r_m": centres.round(5).tolist(), "z_m": top.round(5).tolist()}}


def channel_heap(phi: float, cells: int = CELLS, dx: float = DX, device: str = "cpu", floor: float = ROUGH_FLOOR,
                 speed: float = SPEED) -> dict:
    """Pour a heap of ``cells`` cells' height at slope φ (deg) in the collapsed columns' plane-strain channel
    (two cells wide, smooth side walls): a stream of radius 0.75 dx across the channel's middle, at half
    the rest density and ``speed`` m/s, its outlet ``OUTLET`` above the heap to come; its flank slope,
    fitted as the cone's on both sides.  A diagnosis, not scored: the channel's heaps against the cones."""
    spacing = dx / common.PPC
    height, width = cells * dx, 2 * dx
    tan_phi = math.tan(math.radians(phi))
    volume = height**2 / tan_phi * width
    count = int(volume / spacing**3)
    length = math.ceil(2.6 * height / tan_phi / dx) * dx  # the heap's base, 2·H/tan φ, and room at its toes
    radius = 0.75 * dx
    seconds = volume / (0.5 * math.pi * radius**2 * speed)
    dom = common.channel(length, width, height + 2 * OUTLET, dx)
    head = (length / 2, width / 2, height + OUTLET)
    sol, wall = pour(f"channel heap, φ = {phi:g}°, {cells} cells high", dom, phi, floor, device, head, radius, speed,
                     count, spacing, seconds)
    xp = sol.positions().astype(np.float64)
    off = np.abs(xp[:, 0] - head[0])
    centres, top = common.top_surface(off, xp[:, 2], np.arange(0.0, off.max() + spacing, spacing), spacing)
    slope = common.flank_slope(centres, top)
    return {"phi_deg": phi, "heap_slope_deg": slope, "error_deg": slope - phi, "cells_high": cells, "dx_m": dx,
            "particles": count, "pour_s": seconds, "wall_s": wall,
            "profile": {"x_m": centres.round(5).tolist(), "z_m": top.round(5).tolist()}}


def collapsed_column(phi: float, cells: int, dx: float, device: str = "cpu", release: float | None = None) -> dict:
    """The deposit slope of a column of aspect ratio 1 collapsed in the channel (``column_collapse``);
    ``release`` None: the gate lifted at once, a number: lifted at release·√(g·H0) m/s.  Also the
    same fit on the part of the surface behind the gate's place (x < L0: sand that drained away from
    under it) and beyond it (sand that spilled out and heaped up)."""
    row = column_collapse.collapse(1.0, cells, dx, phi, ROUGH_FLOOR, device, release=release)
    slope = row["deposit_slope_deg"]
    return {"phi_deg": phi, "release": release, "deposit_slope_deg": slope, "error_deg": slope - phi,
            "behind_gate_deg": row["deposit_slope_behind_gate_deg"],
            "beyond_gate_deg": row["deposit_slope_beyond_gate_deg"],
            "cells_across": cells, "dx_m": dx, "runout": row["runout"], "height": row["height"],
            "wall_s": row["wall_s"], "profile": row["profile"]}


def hollow_cylinder(phi: float, cells: int = HOLLOW_CELLS, dx: float = DX, device: str = "cpu",
                    release: float = RELEASE, floor: float = ROUGH_FLOOR) -> dict:
    """The hollow-cylinder method: a smooth cylinder of radius R0 = ``cells`` cells on the base, filled
    with sand to H0 = ``HOLLOW_ASPECT``·R0 and settled, is lifted at ``release``·√(g·H0) m/s; the flank
    slope (deg) of the heap left, fitted as the poured pile's."""
    spacing = dx / common.PPC
    r0 = cells * dx
    h0 = HOLLOW_ASPECT * r0
    cone_radius = (3.0 * r0**2 * h0 / math.tan(math.radians(phi))) ** (1.0 / 3.0)  # the heap as a cone at φ
    side = math.ceil(2.0 * (1.3 * cone_radius + 2 * dx) / dx) * dx
    height = 1.1 * h0 + 3 * dx
    axis = (side / 2, side / 2)
    x = common.lattice((axis[0] - r0, axis[1] - r0, 0.0), (axis[0] + r0, axis[1] + r0, h0), spacing)
    x = x[np.hypot(x[:, 0] - axis[0], x[:, 1] - axis[1]) < r0]
    dom = common.channel(side, side, height, dx)
    cfg = common.config(floor)
    with common.Timer(f"hollow cylinder, φ = {phi:g}°, radius {cells} cells") as timer:
        sol = MPMSolver(common.sand(x, spacing, dom, common.material(phi)), cfg, device)
        sol.set_cylinder_gate(axis, r0, 0.0)
        common.run_to_rest(sol, 0.05, 0.5, speed=2e-3, progress=timer.beat)
        column_collapse.lift_gate(sol, lambda bottom: sol.set_cylinder_gate(axis, r0, bottom), height,
                                  release * math.sqrt(cfg.gravity * h0), progress=timer.beat)
        fall = math.sqrt(h0 / cfg.gravity)
        common.run_to_rest(sol, sol.time + 4.0 * fall, sol.time + 20.0 * fall + 0.3, speed=2e-3,
                           progress=timer.beat)
    centres, top = common.radial_surface(sol.positions().astype(np.float64), axis, spacing)
    slope = common.flank_slope(centres, top)
    return {"phi_deg": phi, "release": release, "deposit_slope_deg": slope, "error_deg": slope - phi,
            "radius_cells": cells, "aspect": HOLLOW_ASPECT, "dx_m": dx, "peak_m": float(top.max()),
            "particles": int(len(x)), "steps": sol.steps, "wall_s": timer.seconds,
            "profile": {"r_m": centres.round(5).tolist(), "z_m": top.round(5).tolist()}}


def plot(piles: list[dict], heaps: list[dict], columns: list[dict], cylinders: list[dict]):
    plt = common.pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    p = np.array([20.0, 45.0])
    ax1.plot(p, p, "k-", label="angle of repose = φ")
    ax1.fill_between(p, p - TOLERANCE, p + TOLERANCE, color="0.9")
    ax1.plot([r["phi_deg"] for r in piles], [r["pile_slope_deg"] for r in piles], "o", label="poured pile")
    ax1.plot([r["phi_deg"] for r in heaps], [r["heap_slope_deg"] for r in heaps], "D", mfc="none",
             label="heap poured in the channel (not scored)")
    for slow, marker in ((False, "s"), (True, "^")):
        sel = [r for r in columns if (r["release"] is not None) == slow]
        label = (f"column released at {sel[0]['release']:g}·√(g·H0)" if slow and sel
                 else "collapsed column, gate lifted at once")
        ax1.plot([r["phi_deg"] for r in sel], [r["deposit_slope_deg"] for r in sel], marker, label=label)
    speeds = ", ".join(sorted({f"{r['release']:g}" for r in cylinders}))
    ax1.plot([r["phi_deg"] for r in cylinders], [r["deposit_slope_deg"] for r in cylinders], "v",
             label=f"hollow cylinder lifted at {speeds}·√(g·H0)")
    ax1.set(xlabel="friction angle φ (°)", ylabel="measured slope (°)", title="angle of repose")
    ax1.legend(fontsize=8)
    for r in piles:
        ax2.plot(r["profile"]["r_m"], r["profile"]["z_m"], label=f"pile, φ = {r['phi_deg']:g}°")
    for r in cylinders:
        ax2.plot(r["profile"]["r_m"], r["profile"]["z_m"], "--", label=f"hollow cylinder, φ = {r['phi_deg']:g}°")
    ax2.set(xlabel="r (m)", ylabel="z (m)", title="heap profiles", aspect="equal")
    ax2.legend(fontsize=8)
    return fig


def main(argv=None) -> int:
    ap = common.arguments(__doc__.splitlines()[0])
    ap.add_argument("--phis", default=None, help="friction angles, degrees (default 25,32,40; fast: 32)")
    ap.add_argument("--no-column", action="store_true",
                    help="only the poured piles (no collapsed column, no hollow cylinder)")
    ap.add_argument("--release", type=float, default=RELEASE,
                    help=f"the slow gate's and the hollow cylinder's speed over √(g·H0), in (0, 1] (default {RELEASE:g})")
    ap.add_argument("--flux", type=float, default=1.0,
                    help="the piles' feed rate as a share of the default stream's, in (0, 1] (default 1)")
    args = ap.parse_args(argv)
    if not 0.0 < args.flux <= 1.0:
        ap.error("--flux must be in (0, 1]")
    if not 0.0 < args.release <= 1.0:
        ap.error("--release must be in (0, 1]")
    phis = [float(v) for v in args.phis.split(",")] if args.phis else ([32.0] if args.fast else [25.0, 32.0, 40.0])
    cells = (FAST_CELLS if args.fast else CELLS) * args.refine
    col_cells = (column_collapse.FAST_CELLS if args.fast else column_collapse.CELLS) * args.refine
    hollow_cells = (HOLLOW_FAST_CELLS if args.fast else HOLLOW_CELLS) * args.refine
    piles, heaps, columns, cylinders = [], [], [], []
    for phi in phis:
        r = poured_pile(phi, cells, DX / args.refine, args.device, flux=args.flux)
        piles.append(r)
        print(f"φ={phi:g}: poured pile {r['pile_slope_deg']:.1f}° ({r['error_deg']:+.1f}°), {r['particles']} particles, "
              f"{r['wall_s']:.0f} s", flush=True)
        k = channel_heap(phi, cells, DX / args.refine, args.device)
        heaps.append(k)
        print(f"φ={phi:g}: heap poured in the channel (plane strain, not scored) {k['heap_slope_deg']:.1f}° "
              f"({k['error_deg']:+.1f}°), {k['wall_s']:.0f} s", flush=True)
        if not args.no_column:
            for release in (None, args.release):
                c = collapsed_column(phi, col_cells, column_collapse.DX / args.refine, args.device, release)
                columns.append(c)
                how = "gate lifted at once" if release is None else f"released at {release:g}·√(g·H0)"
                print(f"φ={phi:g}: collapsed column, {how}: {c['deposit_slope_deg']:.1f}° ({c['error_deg']:+.1f}°; "
                      f"behind the gate {c['behind_gate_deg']:.1f}°, beyond it {c['beyond_gate_deg']:.1f}°), "
                      f"{c['wall_s']:.0f} s", flush=True)
            h = hollow_cylinder(phi, hollow_cells, DX / args.refine, args.device, args.release)
            cylinders.append(h)
            print(f"φ={phi:g}: hollow cylinder: {h['deposit_slope_deg']:.1f}° ({h['error_deg']:+.1f}°), "
                  f"{h['wall_s']:.0f} s", flush=True)
    ok = all(abs(r["error_deg"]) <= TOLERANCE for r in piles + columns + cylinders)
    record = {"experiment": "angle of repose", "reference": "ISO 4324 fixed funnel; Al-Hashemi & Al-Amoudi 2018",
              "tolerance_deg": TOLERANCE, "all_within_tolerance": ok, "poured_piles": piles, "channel_heaps": heaps, "collapsed_columns": columns,
              "hollow_cylinders": cylinders}
    js, png = common.write(args.out, "angle_of_repose" + ("_fast" if args.fast else ""), record,
                           plot(piles, heaps, columns, cylinders))
    print(f"wrote {js} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
