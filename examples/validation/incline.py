"""Free-surface flow down a rough incline: the slope where a flowing sand layer stops is its friction angle.

    python examples/validation/incline.py [--fast] [--out DIR] [--refine 2] [--phis 25,32,40] [--length 60]
                                          [--device cpu]

Laboratory law (Pouliquen 1999, "Scaling laws in granular flows down rough inclined planes",
Phys. Fluids 11, 542; GDR MiDi 2004, Eur. Phys. J. E 14, 341; Forterre & Pouliquen 2008, Annu.
Rev. Fluid Mech. 40, 1): a layer of thickness h on a rough plane at angle θ flows steadily only
above θ_stop(h); for layers many grains thick tan θ_stop → μ_s, the static friction coefficient of
the sand, whose angle is the angle of repose.  A continuum with the friction law τ = tan φ · p
has no h_stop: its layers decelerate below θ = φ and accelerate above, whatever their depth.  Nor
has the μ(I) rise of the friction in fast flows (``SandMaterial.friction_rise``; Jop, Forterre &
Pouliquen 2006): a layer coming to rest has I → 0 and the friction tan φ.

Simulation: a layer ``CELLS`` cells thick and 60 long (15 cm; ``--refine`` keeps the size) on
a rough table (``ROUGH_FLOOR``), gravity tilted by θ (``SimConfig.incline``), both ends free; it
starts sheared (v = γ̇ z, γ̇ = 10/s, the profile of a flowing layer) and the depth-averaged speed
of its middle third is read after the start-up (20 ms) and 40 ms later: growing, it flows on;
shrinking, it stops.  Bisection on θ gives the critical slope θ_c; the law says θ_c = φ.  (With
the compression-cone match of Klar et al. 2016 the same layer runs on up to θ_c ≈ atan(√3·2 sin φ /
(3 − sin φ)), 36.5° for φ = 32°.)

The table is a Coulomb table exactly as rough as the sand (``SimConfig.floor_friction`` capped at
tan φ by the solver; see ``FINDINGS.md`` for the still nodes it replaced, which held the layer back
by the step).  θ_c is 23.3°, 30.7° and 39.1° for φ = 25°, 32° and 40° at 8 cells deep (2-core CPU,
the default sand and step); four times as long (``--length 240``, 60 cm; an H200) the layer stops
at 24.4°, 31.4° and 39.4°, against 23.3°, 30.7° and 39.1° at 60 cells in the same run: its free
ends cost the short layer up to 1.1°.  (The double-shearing flow of the branch
``experiment/ds3d``, whose flowing layers carry σ_xx ≠ σ_zz, loses more to the ends: 22.9°, 29.6°,
34.6° at 60 cells, 24.1°, 31.1°, 34.9° at 240.)"""

from __future__ import annotations

import sys

import numpy as np

import common
from sandwarp.physics.config import ROUGH_FLOOR
from sandwarp.physics.solver import MPMSolver

DX = 0.0025  # m
CELLS = 8  # layer thickness in cells (default resolution)
FAST_CELLS = 4
LENGTH = 60 * DX  # m, the layer's length (60 cells at the default resolution)
PAD = 20 * DX  # m of free table beyond each end of the layer
SHEAR = 10.0  # 1/s, the initial shear rate
TOLERANCE = 2.0  # degrees


def layer_speed_change(theta: float, phi: float, cells: int = CELLS, dx: float = DX, device: str = "cpu",
                       length: float = LENGTH) -> tuple[float, float]:
    """(speed after the start-up, speed 40 ms later), m/s, of the middle third of a layer ``cells`` cells deep
    and ``length`` m long, sheared, at slope θ (deg)."""
    spacing = dx / common.PPC
    depth, pad = cells * dx, PAD
    width = 2 * dx
    x = common.lattice((pad, 0.0, 0.0), (pad + length, width, depth), spacing)
    v = np.zeros_like(x)
    v[:, 0] = SHEAR * x[:, 2]
    dom = common.channel(length + 2 * pad, width, 2 * depth + 3 * dx, dx)
    sol = MPMSolver(common.sand(x, spacing, dom, common.material(phi), v), common.config(ROUGH_FLOOR, theta), device)
    mid = (x[:, 0] > pad + length / 3) & (x[:, 0] < pad + 2 * length / 3)
    sol.advance(0.02)
    v1 = float(sol.velocities()[mid, 0].mean())
    sol.advance(0.06)
    return v1, float(sol.velocities()[mid, 0].mean())


def critical_slope(phi: float, cells: int = CELLS, dx: float = DX, device: str = "cpu", span: float = 6.0,
                   steps: int = 5, length: float = LENGTH) -> dict:
    """θ_c (deg) between the steepest slope where the layer (``length`` m long) slows and the gentlest where it
    speeds up."""
    lo, hi = phi - span, phi + span
    tried = []
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        v1, v2 = layer_speed_change(mid, phi, cells, dx, device, length)
        tried.append({"theta_deg": mid, "speed_m_s": [v1, v2]})
        if v2 > v1:
            hi = mid
        else:
            lo = mid
    theta_c = 0.5 * (lo + hi)
    return {"phi_deg": phi, "critical_slope_deg": theta_c, "error_deg": theta_c - phi, "bracket_deg": [lo, hi],
            "cells_deep": cells, "dx_m": dx, "length_m": length, "tried": tried}


def plot(rows: list[dict]):
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    p = np.array([20.0, 45.0])
    ax.plot(p, p, "k-", label="law: θ_stop = φ (thick layers)")
    ax.fill_between(p, p - TOLERANCE, p + TOLERANCE, color="0.9")
    for cells in sorted({r["cells_deep"] for r in rows}):
        sel = [r for r in rows if r["cells_deep"] == cells]
        ax.errorbar([r["phi_deg"] for r in sel], [r["critical_slope_deg"] for r in sel],
                    yerr=[0.5 * (r["bracket_deg"][1] - r["bracket_deg"][0]) for r in sel], fmt="o",
                    label=f"MPM, layer {cells} cells deep")
    ax.set(xlabel="friction angle φ (°)", ylabel="critical slope θ_c (°)", title="flow on a rough incline")
    ax.legend(fontsize=8)
    return fig


def main(argv=None) -> int:
    ap = common.arguments(__doc__.splitlines()[0])
    ap.add_argument("--phis", default="25,32,40")
    ap.add_argument("--length", type=int, default=round(LENGTH / DX),
                    help=f"the layer's length in default cells, 20–2000 (default {round(LENGTH / DX)}; --refine keeps it in metres)")
    args = ap.parse_args(argv)
    if not 20 <= args.length <= 2000:
        ap.error("--length must be 20–2000 cells")
    phis = [float(v) for v in args.phis.split(",")]
    cells = (FAST_CELLS if args.fast else CELLS) * args.refine
    rows = []
    for phi in phis:
        with common.Timer() as timer:
            r = critical_slope(phi, cells, DX / args.refine, args.device, steps=4 if args.fast else 5,
                               length=args.length * DX)
        r["wall_s"] = timer.seconds
        rows.append(r)
        print(f"φ={phi:g}: θ_c = {r['critical_slope_deg']:.1f}° ({r['error_deg']:+.1f}°), {timer.seconds:.0f} s", flush=True)
    record = {"experiment": "flow down a rough incline", "reference": "Pouliquen 1999; GDR MiDi 2004",
              "tolerance_deg": TOLERANCE, "all_within_tolerance": all(abs(r["error_deg"]) <= TOLERANCE for r in rows),
              "rows": rows}
    js, png = common.write(args.out, "incline" + ("_fast" if args.fast else ""), record, plot(rows))
    print(f"wrote {js} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
