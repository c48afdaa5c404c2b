"""Granular column collapse in a channel: normalised runout and final height against the laboratory laws.

    python examples/validation/column_collapse.py [--fast] [--out DIR] [--refine 2] [--aspects 0.5,1,1.5,3]
                                                  [--phi 32] [--floor rough|glass] [--release R] [--cfl 0.8]
                                                  [--friction-rise 0.26] [--maps]
                                                  [--device cpu]

Laboratory set-up (Lube, Huppert, Sparks & Freundt 2005, "Collapses of two-dimensional granular
columns", Phys. Rev. E 72, 041301): a column of dry sand, length L0 along a channel and height H0
(aspect ratio a = H0/L0), stands against the channel's end wall behind a gate; the gate is lifted
at once and the sand spreads along the channel between smooth perspex side walls.  The final
runout L∞ and height H∞ (the deposit's highest point) follow, independently of the granular
material,

    ΔL/L0 = (L∞ − L0)/L0 ≈ 1.2 a          for a ≲ 1.8,      ≈ 1.9 a^{2/3}   for a ≳ 2.8,
    H∞/L0 ≈ a  (the top is not reached)   for a ≲ 1.15,     ≈ a^{2/5}       for a ≳ 1.15,

with a transition between a ≈ 1.8 and 2.8 (Lajeunesse, Monnier & Homsy 2005, Phys. Fluids 17,
103302, find the same exponents in a rectangular channel; the coefficients of all these fits are
collected by Lagrée, Staron & Popinet 2011, J. Fluid Mech. 686, 378, eqs. 3.1–3.2).  Aspect ratios
in the transition are reported against both branches and not scored.

Simulation: the channel is the canvas (x along it, y across), the side walls and the end wall are
the solver's smooth walls, the channel width is two cells (plane strain: nothing varies across a
frictionless channel) and the base is the light table's glass (``SimConfig.floor_friction`` 0.5,
below tan φ): smooth, as the channel floors of these experiments, on which the materials slide at a
lower friction angle than they shear within themselves (Balmforth & Kerswell 2005, J. Fluid Mech.
538, 399, measure both angles for their materials); ``--floor rough`` is a base as rough as the sand
(``ROUGH_FLOOR``: the solver caps its friction at tan φ, so the sand shears within itself).  The
column first settles behind the gate (a wall at x = L0) into its geostatic state, then its particles
with their elastic state move into the long channel, at rest: the gate is gone at t = 0 (with
``--release R``, a gate at x = L0 is lifted at R·√(g·H0) instead: ``MPMSolver.set_gate``, a smooth
plate the sand passes only below its edge; Sarlin et al. 2021, Phys. Rev. E 104, 064904, vary that
speed).  Resolution: ``cells`` grid cells across the column's smaller side (default 12 at
dx = 2.5 mm; ``--refine 2`` halves dx at the same physical column).  Measured at rest: the front L∞
where 99.9 % of the sand lies behind (a stray grain does not count), H∞ the highest point of the
surface, and the deposit's flank slope (20–80 % of H∞), its angle of repose; and, to see the toe,
the fronts where the deposit is still 1, 2 and 3 mm thick (``runout_at_thickness``, a few grains of
sand: the continuum's toe thins to what the grid can hold).  ``--maps`` also draws each column's
particles at eight moments from the gate's opening to rest (``common.ParticleMaps``: their pressure,
and the separated sand that carries none).

The default sand's friction rises in fast flows (``SandMaterial.friction_rise``, the μ(I) rheology
of Jop, Forterre & Pouliquen 2006, Nature 441, 727: Δμ = 0.26, I₀ = 0.279, grains 0.5 mm);
``--friction-rise 0`` runs the rate-independent sand.  Where it stands (2-core CPU, the default sand
and step, ``SimConfig.cfl`` 0.8, φ = 32°): on the glass the runout errors for a = 0.5, 1, 1.5, 3
are −20, −14, −4, −11 % at 12 cells (the default) and −8, −5, +3, −4 % at 24, every one within the
bound, the final heights −4 to −10 %; at a = 1.5 the fronts where the deposit is 1, 2 and 3 mm thick
are at −3, −12, −21 % at 12 cells.  On the rough base: −25, −25, −16, −20 % at 12 cells and −18,
−14, −8, −11 % at 24.  On an H100 (CUDA, the same code) the 12-cell figures are the CPU's, and at 48
cells the glass gives +3, +6, +9, −8 % and the rough base −9, −8, +2, −13 %.  How the runouts
depend on the time step (the APIC transfer damps the flow a little at every step), on the friction
rise, the base and the grid, and what was tried against the coarse grid's shortfall, is in
``FINDINGS.md`` next to this script."""

from __future__ import annotations

import math
import sys

import numpy as np

import common
from sandwarp.physics.config import ROUGH_FLOOR, SimConfig
from sandwarp.physics.material import MAX_FRICTION_RISE, SandMaterial
from sandwarp.physics.solver import MPMSolver

DX = 0.0025  # m, default cell
CELLS = 12  # cells across the column's smaller side (default resolution)
FAST_CELLS = 6
ASPECTS = (0.5, 1.0, 1.5, 3.0)
TOLERANCE = 0.20  # the bound on |error| against the law
TOE_THICKNESSES = (0.001, 0.002, 0.003)  # m: a few grains of sand (0.2–0.5 mm), where a photographed front ends
MAPS_PERIOD = 0.02  # s of simulated time between the particle maps' snapshots (``--maps``; it doubles as they fill)
GLASS = SimConfig().floor_friction
FLOORS = {"rough": ROUGH_FLOOR, "glass": GLASS}


def runout_law(a: float) -> float | None:
    """ΔL/L0 of Lube et al. 2005; None inside the transition 1.8 < a < 2.8."""
    if a <= 1.8:
        return 1.2 * a
    if a >= 2.8:
        return 1.9 * a ** (2.0 / 3.0)
    return None


def height_law(a: float) -> float:
    """H∞/L0 of Lube et al. 2005."""
    return a if a <= 1.15 else a**0.4


def column_size(a: float, cells: int) -> tuple[int, float]:
    """(L0 in whole cells, H0 / dx) of a column with ``cells`` cells across its smaller side."""
    l0 = cells if a >= 1.0 else max(1, round(cells / a))
    return l0, a * l0


def runout_where_thick(centres: np.ndarray, top: np.ndarray, thickness: float, spacing: float, l0: float) -> float:
    """(x − L0)/L0 of the far edge of the last surface bin (``common.top_surface``, bins one particle
    spacing wide) where the deposit is at least ``thickness`` m thick; 0 if it is nowhere."""
    thick = top >= thickness
    return (float(centres[thick].max()) + spacing / 2 - l0) / l0 if thick.any() else 0.0


def lift_gate(sol: MPMSolver, stand, top: float, speed: float, chunk: float = 2e-3, progress=None) -> None:
    """Lift a gate at ``speed`` (m/s) from the base until its edge clears ``top`` (m), then take it away;
    ``stand(bottom)`` stands the gate with its lower edge at ``bottom`` m (``MPMSolver.set_gate``);
    ``progress``: the solver's ``advance`` callback."""
    t0 = sol.time
    stand(0.0)
    while (bottom := speed * (sol.time - t0)) < top:
        stand(bottom)
        sol.advance(sol.time + chunk, progress)
    sol.set_gate(None)


def collapse(a: float, cells: int = CELLS, dx: float = DX, phi: float = 32.0, floor: float = GLASS,
             device: str = "cpu", width_cells: int = 2, release: float | None = None,
             cfl: float = SimConfig.cfl, friction_rise: float = SandMaterial.friction_rise,
             maps: common.ParticleMaps | None = None) -> dict:
    """Collapse one column; the figures of its deposit (see the module docstring).

    ``release``: None lifts the gate at once (the dam break of the laboratory laws); a number
    lifts it at ``release``·√(g·H0) m/s (Sarlin et al. 2021; small: a quasi-static release).
    ``maps``: records the particles from the gate's opening to rest (``common.ParticleMaps``)."""
    l0_cells, h0_cells = column_size(a, cells)
    L0, H0 = l0_cells * dx, h0_cells * dx
    law = runout_law(a)
    reach = L0 * (1.0 + (law if law is not None else 1.9 * a ** (2.0 / 3.0)))
    length = math.ceil((1.5 * reach + 4 * dx) / dx) * dx
    width, height = width_cells * dx, 1.1 * H0 + 3 * dx
    spacing = dx / common.PPC
    mat, cfg = common.material(phi, friction_rise), common.config(floor, cfl=cfl)
    x = common.lattice((0.0, 0.0, 0.0), (L0, width, H0), spacing)
    with common.Timer(f"collapse, a = {a:g}, {cells} cells across") as timer:
        gate = MPMSolver(common.sand(x, spacing, common.channel(L0, width, height, dx), mat), cfg, device)
        common.run_to_rest(gate, 0.05, 0.5, speed=2e-3, progress=timer.beat)
        settled = gate.positions().copy()
        sol = MPMSolver(common.sand(settled, spacing, common.channel(length, width, height, dx), mat), cfg, device)
        common.move_state(gate, sol)
        fall = math.sqrt(H0 / cfg.gravity)

        def beat(t: float) -> None:
            timer.beat(t)
            if maps is not None:
                maps.record(sol, t)

        if release is not None:
            lift_gate(sol, lambda bottom: sol.set_gate(L0, bottom), height, release * math.sqrt(cfg.gravity * H0),
                      progress=beat)
        common.run_to_rest(sol, 4.0 * fall, 20.0 * fall + 0.3, speed=2e-3, progress=beat)
        if maps is not None:
            maps.record(sol, sol.time, force=True)  # the deposit at rest
    xp = sol.positions().astype(np.float64)
    front = float(np.percentile(xp[:, 0], 99.9)) + spacing / 2
    edges = np.arange(0.0, xp[:, 0].max() + 2 * spacing, spacing)
    centres, top = common.top_surface(xp[:, 0], xp[:, 2], edges, spacing)
    runout, h_inf = (front - L0) / L0, float(top.max()) / L0
    toe = {f"{t * 1e3:g} mm": runout_where_thick(centres, top, t, spacing, L0) for t in TOE_THICKNESSES}
    hl = height_law(a)
    return {
        "aspect": a, "release": release, "cfl": cfl, "friction_rise": friction_rise, "L0_m": L0, "H0_m": H0, "cells_across": cells, "dx_m": dx, "phi_deg": phi,
        "floor_friction": "rough" if math.isinf(floor) else floor,
        "runout": runout, "runout_law": law, "runout_error": None if law is None else common.relative_error(runout, law),
        "runout_branches": [1.2 * a, 1.9 * a ** (2.0 / 3.0)], "runout_at_thickness": toe,
        "height": h_inf, "height_law": hl, "height_error": common.relative_error(h_inf, hl),
        "deposit_slope_deg": common.flank_slope(centres, top),
        "deposit_slope_behind_gate_deg": common.flank_slope(centres, top, within=(0.0, L0)),
        "deposit_slope_beyond_gate_deg": common.flank_slope(centres, top, within=(L0, math.inf)),
        "max_speed_m_s": float(np.abs(sol.velocities()).max()), "particles": int(len(xp)), "steps": gate.steps + sol.steps,
        "simulated_s": sol.time, "wall_s": timer.seconds,
        "profile": {"x_over_L0": (centres / L0).round(4).tolist(), "z_over_L0": (top / L0).round(4).tolist()},
    }


def passes(row: dict, tolerance: float = TOLERANCE) -> bool:
    """Runout (where the law is defined) and final height within ``tolerance`` of the law."""
    ok = abs(row["height_error"]) <= tolerance
    return ok and (row["runout_error"] is None or abs(row["runout_error"]) <= tolerance)


def plot(rows: list[dict]):
    plt = common.pyplot()
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.2))
    a = np.linspace(0.3, 3.5, 200)
    lin, powr = 1.2 * a, 1.9 * a ** (2 / 3)
    ax1.plot(a[a <= 1.8], lin[a <= 1.8], "k-", label="Lube et al. 2005: 1.2 a")
    ax1.plot(a[a >= 2.8], powr[a >= 2.8], "k--", label="1.9 a^(2/3)")
    ax1.fill_between(a, 0.8 * np.where(a <= 2.3, lin, powr), 1.2 * np.where(a <= 2.3, lin, powr), color="0.9")
    ax2.plot(a, np.where(a <= 1.15, a, a**0.4), "k-", label="Lube et al. 2005: a, a^(2/5)")
    for cells in sorted({r["cells_across"] for r in rows}):
        sel = [r for r in rows if r["cells_across"] == cells]
        lab = f"MPM, {cells} cells across"
        ax1.plot([r["aspect"] for r in sel], [r["runout"] for r in sel], "o", label=lab)
        ax2.plot([r["aspect"] for r in sel], [r["height"] for r in sel], "o", label=lab)
    for r in rows:
        ax3.plot(r["profile"]["x_over_L0"], r["profile"]["z_over_L0"], lw=1,
                 label=f"a = {r['aspect']:g}, {r['cells_across']} cells")
    ax1.set(xlabel="a = H0/L0", ylabel="(L∞ − L0)/L0", title="runout (grey: ±20 %)")
    ax2.set(xlabel="a = H0/L0", ylabel="H∞/L0", title="final height")
    ax3.set(xlabel="x/L0", ylabel="z/L0", title="deposits")
    for ax in (ax1, ax2, ax3):
        ax.legend(fontsize=7)
    return fig


def main(argv=None) -> int:
    ap = common.arguments(__doc__.splitlines()[0])
    ap.add_argument("--aspects", default=None, help="comma-separated aspect ratios (default 0.5,1,1.5,3; fast: 1,3)")
    ap.add_argument("--phi", type=float, default=32.0)
    ap.add_argument("--floor", choices=sorted(FLOORS), default="glass")
    ap.add_argument("--cells", type=int, default=None, help="cells across the column's smaller side at --refine 1")
    ap.add_argument("--release", type=float, default=None,
                    help="lift the gate at this share of sqrt(g H0), in (0, 10] (default: at once)")
    ap.add_argument("--cfl", type=float, default=SimConfig.cfl,
                    help=f"CFL number of the time step, in (0, 1] (default {SimConfig.cfl:g})")
    ap.add_argument("--maps", action="store_true",
                    help="also draw each column's particles through its collapse: column_collapse_maps_a<a>.png")
    ap.add_argument("--friction-rise", type=float, default=SandMaterial.friction_rise,
                    help=f"the sand's μ(I) rise Δμ, in [0, {MAX_FRICTION_RISE:g}] "
                         f"(default {SandMaterial.friction_rise:g}; 0: rate-independent)")
    args = ap.parse_args(argv)
    if args.release is not None and not 0.0 < args.release <= 10.0:
        ap.error("--release must be in (0, 10]")
    if not 0.0 < args.cfl <= 1.0:
        ap.error("--cfl must be in (0, 1]")
    if not 0.0 <= args.friction_rise <= MAX_FRICTION_RISE:
        ap.error(f"--friction-rise must be in [0, {MAX_FRICTION_RISE:g}]")
    aspects = [float(v) for v in args.aspects.split(",")] if args.aspects else ([1.0, 3.0] if args.fast else list(ASPECTS))
    cells = (args.cells or (FAST_CELLS if args.fast else CELLS)) * args.refine
    dx = DX / args.refine
    rows, suffix = [], "_fast" if args.fast else ""
    for a in aspects:
        maps = common.ParticleMaps(MAPS_PERIOD) if args.maps else None
        r = collapse(a, cells, dx, args.phi, FLOORS[args.floor], args.device, release=args.release, cfl=args.cfl,
                     friction_rise=args.friction_rise, maps=maps)
        rows.append(r)
        err = "transition" if r["runout_error"] is None else f"{100 * r['runout_error']:+.0f}%"
        print(f"a={a:g}: runout {r['runout']:.2f} (law {r['runout_law'] or float('nan'):.2f}, {err}), "
              f"H/L0 {r['height']:.2f} (law {r['height_law']:.2f}, {100 * r['height_error']:+.0f}%), "
              f"slope {r['deposit_slope_deg']:.1f}°, {r['particles']} particles, {r['wall_s']:.0f} s", flush=True)
        if maps is not None:
            figure = maps.figure(r["L0_m"], f"a = {a:g}, {cells} cells, φ = {args.phi:g}°", "L0", marks=(1.0,))
            print(f"wrote {common.write_figure(args.out, f'column_collapse_maps_a{a:g}{suffix}', figure)}")
    record = {"experiment": "column collapse in a channel", "reference": "Lube et al. 2005, Phys. Rev. E 72, 041301",
              "release": args.release,  # None: the laws' dam break; a slow release runs out shorter (Sarlin et al. 2021)
              "tolerance": TOLERANCE, "all_within_tolerance": all(passes(r) for r in rows), "rows": rows}
    js, png = common.write(args.out, "column_collapse" + suffix, record, plot(rows))
    print(f"wrote {js} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
