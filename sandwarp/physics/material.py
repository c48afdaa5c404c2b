"""The sand's material: dry quartz sand, Mohr–Coulomb elastoplastic (``material`` JSON of particles.npz)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields

from sandwarp import safe_json
from sandwarp.errors import SandwarpError


PACKING_FRACTION = 0.6  # solid fraction of the poured sand: the grains' density is density / 0.6
MAX_GRAIN_DIAMETER = 0.01  # m, gravel
MAX_FRICTION_RISE = 2.0
MAX_INERTIAL_NUMBER_SCALE = 10.0
#: keys added to the ``material`` JSON after the first five; a file without them gets their defaults
OPTIONAL_KEYS = ("grain_diameter", "friction_rise", "inertial_number_scale")


@dataclass(frozen=True)
class SandMaterial:
    """Dry sand for the MPM solver; every field can be overridden.

    Attributes:
        density: bulk density of the poured sand, kg/m³ (dry quartz sand ≈ 1500–1700).
        youngs_modulus: Young's modulus E of the sand skeleton, Pa.  Real packed sand is stiffer
            (MPa); 1e5 Pa keeps the elastic wave speed near 9 m/s, so the CFL time step stays
            practical (≈ 4e-5 s at 1 mm cells), while the elastic strain under a few centimetres
            of sand stays below 1 %, so piles behave as stiff granular matter.
        poisson_ratio: ν, dimensionless.
        friction_angle: friction angle φ of the flowing sand, degrees: τ = tan φ · p in a steady
            shear flow, so φ is the slope at which surface avalanches stop, the angle of repose
            of a heap (dry quartz sand ≈ 30–35; Al-Hashemi & Al-Amoudi 2018 review the measured
            angles).  The Mohr–Coulomb surface is matched to it in simple shear (``mc_sine``);
            below 45°, where tan φ < 1.
        cohesion: cohesion c, Pa (0 for dry sand; > 0 lets the sand take tension up to c·cot φ).
        grain_diameter: d, m: the length of the μ(I) rheology (GDR MiDi 2004; Jop, Forterre &
            Pouliquen 2006, Nature 441, 727): in a flow sheared at γ̇ under the pressure p the
            friction is μ(I) = tan φ + Δμ · I / (I₀ + I), I = γ̇ d / √(p/ρ_s) the inertial number,
            ρ_s = density / ``PACKING_FRACTION`` the grains' density.  Default 0.5 mm, the beads
            whose Δμ and I₀ these defaults are.
        friction_rise: Δμ = μ₂ − tan φ, dimensionless: how much the friction of a fast flow rises
            above the quasi-static tan φ (0.26 for Jop et al.'s beads; 0: rate-independent).
        inertial_number_scale: I₀, dimensionless: the inertial number of half the rise (0.279).
    """

    density: float = 1600.0
    youngs_modulus: float = 1.0e5
    poisson_ratio: float = 0.3
    friction_angle: float = 32.0
    cohesion: float = 0.0
    grain_diameter: float = 5.0e-4
    friction_rise: float = 0.26
    inertial_number_scale: float = 0.279

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SandwarpError(f"material: {f.name} must be a finite number, got {value!r}")
        if self.density <= 0 or self.youngs_modulus <= 0:
            raise SandwarpError("material: density and youngs_modulus must be positive")
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise SandwarpError(f"material: poisson_ratio must be in [0, 0.5), got {self.poisson_ratio}")
        if not 0.0 < self.friction_angle < 45.0:
            raise SandwarpError(f"material: friction_angle must be in (0, 45) degrees, got {self.friction_angle}")
        if self.cohesion < 0:
            raise SandwarpError(f"material: cohesion must be ≥ 0, got {self.cohesion}")
        if not 0.0 < self.grain_diameter <= MAX_GRAIN_DIAMETER:
            raise SandwarpError(f"material: grain_diameter must be in (0, {MAX_GRAIN_DIAMETER}] m, "
                                f"got {self.grain_diameter}")
        if not 0.0 <= self.friction_rise <= MAX_FRICTION_RISE:
            raise SandwarpError(f"material: friction_rise must be in [0, {MAX_FRICTION_RISE}], "
                                f"got {self.friction_rise}")
        if not 0.0 < self.inertial_number_scale <= MAX_INERTIAL_NUMBER_SCALE:
            raise SandwarpError(f"material: inertial_number_scale must be in (0, {MAX_INERTIAL_NUMBER_SCALE}], "
                                f"got {self.inertial_number_scale}")

    @property
    def mu(self) -> float:
        """Shear modulus μ = E / (2(1 + ν)), Pa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lam(self) -> float:
        """Lamé's first parameter λ = Eν / ((1 + ν)(1 − 2ν)), Pa."""
        nu = self.poisson_ratio
        return self.youngs_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def bulk_modulus(self) -> float:
        """K = λ + 2μ/3, Pa."""
        return self.lam + 2.0 * self.mu / 3.0

    @property
    def wave_speed(self) -> float:
        """P-wave speed √((λ + 2μ)/ρ), m/s: the speed the CFL condition must resolve."""
        return math.sqrt((self.lam + 2.0 * self.mu) / self.density)

    @property
    def friction_coefficient(self) -> float:
        """μ = tan φ, dimensionless: the ratio τ/σ_n at which the sand shears in a steady flow.

        It is also the most tangential traction per unit normal stress that a table can pass on to
        the sand touching it: a rougher table makes the sand shear within itself instead
        (``MPMSolver`` caps ``SimConfig.floor_friction`` at it).
        """
        return math.tan(math.radians(self.friction_angle))

    @property
    def mc_sine(self) -> float:
        """sin φ_MC = tan φ of the Mohr–Coulomb surface, dimensionless (``kernels.plasticity.mc_sine``).

        A simple shear with equal normal stresses σ_n (a surface flow on a heap or an incline, where
        the stress follows the shear rate) then yields at τ = tan φ · σ_n: the μ = tan φ friction law
        of dense granular flows (GDR MiDi 2004; Jop, Forterre & Pouliquen 2006) and of their
        stopping slope (Pouliquen 1999).  Triaxial compression, the state under a heap, yields at a
        deviator 2√3 sin φ_MC / (3 − sin φ_MC) times the mean stress: 1.46 times the simple shear's
        at φ = 32°, where a Drucker–Prager cone matched to the flows has one strength for both.
        """
        return self.friction_coefficient

    @property
    def tip_strain(self) -> float:
        """Trace of the Hencky strain at the cone's apex: c·cot φ / K (0 without cohesion).

        The cone √J₂ = tan φ · (p + c·cot φ) then gives τ = c + tan φ · σ_n in simple shear (Coulomb).
        """
        if self.cohesion == 0.0:
            return 0.0
        return self.cohesion / self.friction_coefficient / self.bulk_modulus

    @property
    def rate_inertia(self) -> float:
        """d √ρ_s / μ, m·(kg/m³)^½/Pa: divided by a step h it is ``kernels.plasticity.InertialRise.inertia``.

        A return that takes δ Pa off the shear stress in a step h is a plastic shear rate δ/(μ h),
        so its inertial number is I = (rate_inertia / h) · δ / √p.
        """
        return self.grain_diameter * math.sqrt(self.density / PACKING_FRACTION) / self.mu

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "SandMaterial":
        """Parse the ``material`` JSON string of particles.npz (the first five keys required, ``OPTIONAL_KEYS`` not)."""
        try:
            data = safe_json.loads(text, max_depth=4, max_bytes=64 * 1024)
        except safe_json.JSONLimitError as exc:
            raise SandwarpError(f"particles: material is not valid JSON ({exc})") from None
        if not isinstance(data, dict):
            raise SandwarpError("particles: material must be a JSON object")
        names = [f.name for f in fields(cls) if f.name in data or f.name not in OPTIONAL_KEYS]
        missing = [n for n in names if n not in data]
        if missing:
            raise SandwarpError(f"particles: material lacks {', '.join(missing)}")
        if any(isinstance(data[n], bool) or not isinstance(data[n], (int, float)) for n in names):
            raise SandwarpError("particles: material values must be numbers")
        try:
            return cls(**{n: float(data[n]) for n in names})
        except (TypeError, ValueError, OverflowError):
            raise SandwarpError("particles: material values must be numbers") from None
