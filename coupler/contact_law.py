"""The contact law of both DEM engines: its parameters, its duration and the DEM step rule.

The native DEM (:mod:`coupler.native.dem`) and the LIGGGHTS input writer
(:mod:`coupler.liggghts.writer`) both take from here the damping from the restitution,
the effective moduli and masses, the contact duration t_c and the largest DEM step,
so that a case is accepted or refused the same way, with the same numbers, on both.

Notes
-----
Linear spring-dashpot (the thesis's Voigt model, appendix A.3.4, Eq. (A.3.104) plus
its dashpot): ``m x'' + c x' + k x = 0`` with ``c = 2 zeta sqrt(k m)``. A contact that
starts at ``x = 0`` with speed ``v`` ends when ``x`` is zero again, after

    t_c = pi / omega_d,   omega_d = sqrt(k/m - (c / 2m)^2) = sqrt(k/m) sqrt(1 - zeta^2),

and leaves with ``e v``, ``e = exp(-pi zeta / sqrt(1 - zeta^2))``, so

    zeta(e) = -ln e / sqrt(pi^2 + ln^2 e).

Hertz (``k_n = 4/3 E* sqrt(R* delta)``) has no damping-free closed form with e < 1; its
elastic duration at impact speed ``v`` is ``t_c = 2.87 (m*^2 / (R* E*^2 v))^(1/5)``.
The impact speed of the step rule is the largest of the bodies' speeds, the free-fall
speed over the longest side of the domain ``sqrt(2 |g| L)`` and 0.1 m/s.

The step rule: at most ``DT_FRACTION_MAX = 1/20`` of the shortest contact duration,
the one of two of the lightest bodies (``m* = m_min / 2``, ``R* = r_min / 2``), inside
the 1/20 to 1/50 that the method asks for (``shared/METHOD.md``). ``time.dem_dt`` above
it is refused with both numbers; otherwise the step is ``time.dem_dt`` or
``time.dem_dt_fraction`` t_c.

References
----------
Thesis appendix A.3.4, Eqs. (A.3.71)-(A.3.115).
Johnson, K. L. (1985), Contact Mechanics, Cambridge University Press, sect. 11.4 (Hertz impact).
Schwager, T. & Poeschel, T. (2007), Granular Matter 9, 465 (restitution of the linear dashpot).
Tsuji, Y., Tanaka, T. & Ishida, T. (1992), Powder Technol. 71, 239; LIGGGHTS 3.8 ``gran model hertz``
documentation: ``gamma_n = -2 sqrt(5/6) beta sqrt(S_n m*)``, ``beta = ln e / sqrt(ln^2 e + pi^2)``.
Di Renzo, A. & Di Maio, F. P. (2004), Chem. Eng. Sci. 59, 525 (Hertz-Mindlin, G*).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.errors import CaseError

__all__ = [
    "DT_FRACTION_MAX",
    "MIN_IMPACT_SPEED",
    "MODELS",
    "TANGENTIAL_CAPS",
    "ContactLaw",
    "check_dem_step",
    "contact_duration_hertz",
    "contact_duration_hooke",
    "damping_ratio",
    "dem_step",
    "effective_mass",
    "effective_shear_modulus",
    "effective_youngs_modulus",
    "hertz_damping_factor",
    "impact_speed",
]

#: Largest DEM step as a fraction of the contact duration (the t_c/20 rule), both engines.
DT_FRACTION_MAX = 0.05

#: Smallest impact speed (m/s) of the Hertz contact duration of the step rule.
MIN_IMPACT_SPEED = 0.1

#: Contact models and their kernel codes.
MODELS = {"hooke": 0, "hertz": 1}

#: Coulomb cap variants and their kernel codes (see ``contact_kernels.contact_force``).
TANGENTIAL_CAPS = {"total": 0, "spring": 1}


def damping_ratio(restitution: float) -> float:
    """Damping ratio of the linear dashpot that gives restitution ``e``.

    Parameters
    ----------
    restitution : float
        Normal coefficient of restitution e, in (0, 1].

    Returns
    -------
    float
        ``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` (dimensionless, ``c = 2 zeta sqrt(k m*)``).
    """
    log_e = math.log(restitution)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def hertz_damping_factor(restitution: float) -> float:
    """Factor ``-2 sqrt(5/6) beta`` of the Hertz dashpot ``gamma_n = factor sqrt(S_n m*)`` (LIGGGHTS).

    ``beta = ln e / sqrt(ln^2 e + pi^2) = -zeta(e)``; the factor is dimensionless.
    """
    return 2.0 * math.sqrt(5.0 / 6.0) * damping_ratio(restitution)


def effective_youngs_modulus(youngs_modulus: float, poisson_ratio: float) -> float:
    """E* (Pa) of two bodies of one material: ``1/E* = 2 (1 - nu^2) / E``."""
    return youngs_modulus / (2.0 * (1.0 - poisson_ratio**2))


def effective_shear_modulus(youngs_modulus: float, poisson_ratio: float) -> float:
    """G* (Pa) of two bodies of one material: ``1/G* = 2 (2 - nu) / G``, ``G = E / (2 (1 + nu))``."""
    nu = poisson_ratio
    return youngs_modulus / (4.0 * (2.0 - nu) * (1.0 + nu))


def effective_mass(mass_i: float, mass_j: float = math.inf) -> float:
    """m* (kg) = m_i m_j / (m_i + m_j); ``mass_j`` infinite (a wall, the fixed bed): m_i."""
    if math.isinf(mass_j):
        return float(mass_i)
    return mass_i * mass_j / (mass_i + mass_j)


def contact_duration_hooke(kn: float, m_eff: float, restitution: float) -> float:
    """Duration (s) of a linear spring-dashpot contact: ``pi / (sqrt(k/m*) sqrt(1 - zeta^2))``.

    Parameters
    ----------
    kn : float
        Normal stiffness, N/m.
    m_eff : float
        Effective mass, kg.
    restitution : float
        e, which sets ``zeta``.
    """
    zeta = damping_ratio(restitution)
    return math.pi / (math.sqrt(kn / m_eff) * math.sqrt(1.0 - zeta**2))


def contact_duration_hertz(e_star: float, r_eff: float, m_eff: float, speed: float) -> float:
    """Elastic Hertz contact duration (s) ``2.87 (m*^2 / (R* E*^2 v))^(1/5)`` (Johnson 1985).

    Parameters
    ----------
    e_star : float
        Effective Young's modulus, Pa.
    r_eff : float
        Effective radius, m.
    m_eff : float
        Effective mass, kg.
    speed : float
        Normal impact speed, m/s.
    """
    return 2.87 * (m_eff**2 / (r_eff * e_star**2 * speed)) ** 0.2


def impact_speed(speeds: npt.ArrayLike, gravity: npt.ArrayLike, box_size: npt.ArrayLike) -> float:
    """Impact speed (m/s) of the step rule: max of the body speeds, ``sqrt(2 |g| L_max)`` and 0.1.

    Parameters
    ----------
    speeds : array
        Body speeds (m/s) or velocities (N, 3) (their norms are taken).
    gravity : (3,) array
        m/s^2.
    box_size : (3,) array
        Domain side lengths, m.
    """
    v = np.asarray(speeds, dtype=np.float64)
    if v.ndim == 2:
        v = np.linalg.norm(v, axis=1)
    fastest = float(v.max()) if v.size else 0.0
    fall = math.sqrt(2.0 * float(np.linalg.norm(np.asarray(gravity, dtype=np.float64)))
                     * float(np.max(np.asarray(box_size, dtype=np.float64))))
    return max(fastest, fall, MIN_IMPACT_SPEED)


def check_dem_step(dt: float, t_c: float, source: str = "<case>", key: str = "time.dem_dt") -> None:
    """Refuse a DEM step above ``DT_FRACTION_MAX t_c``, naming both numbers.

    Parameters
    ----------
    dt : float
        The step, s.
    t_c : float
        Shortest contact duration, s.
    source, key : str
        Case file and key for the message.

    Raises
    ------
    CaseError
        ``dt <= 0`` or ``dt > t_c/20``.
    """
    limit = DT_FRACTION_MAX * t_c
    if not dt > 0.0:
        raise CaseError(f"{source}: {key}: must be > 0 (got {dt})")
    if dt > limit * (1.0 + 1e-9):
        raise CaseError(f"{source}: {key}: {dt:.4g} s exceeds the stable DEM step t_c/20 = {limit:.4g} s "
                        f"(t_c = {t_c:.4g} s)")


def dem_step(t_c: float, dem_dt: float | None, dem_dt_fraction: float, source: str = "<case>") -> float:
    """The DEM step (s) of a case: ``time.dem_dt`` (checked by :func:`check_dem_step`) or
    ``time.dem_dt_fraction`` t_c (the fraction must not exceed ``DT_FRACTION_MAX``)."""
    if dem_dt is not None:
        check_dem_step(float(dem_dt), t_c, source)
        return float(dem_dt)
    if dem_dt_fraction > DT_FRACTION_MAX * (1.0 + 1e-12):
        raise CaseError(f"{source}: time.dem_dt_fraction: {dem_dt_fraction:g} exceeds {DT_FRACTION_MAX:g} "
                        f"(the t_c/20 rule)")
    return float(dem_dt_fraction) * t_c


@dataclass(frozen=True)
class ContactLaw:
    """Parameters of the Voigt (Hooke) or Hertz-Mindlin contact (SI units).

    Attributes
    ----------
    model : str
        ``hooke`` or ``hertz``.
    kn, kt : float
        Hooke normal and tangential stiffness, N/m.
    youngs_modulus : float
        Pa (Hertz).
    poisson_ratio : float
    restitution : float
        Normal coefficient of restitution e.
    friction, wall_friction : float
        Coulomb coefficients between grains and against walls.
    rolling_friction : float
        Rolling resistance coefficient mu_r (constant directional torque ``mu_r F_n R*``);
        0 is the thesis model (case key ``contact.rolling_friction``).
    tangential_cap : str
        ``total``: the Coulomb cap acts on spring + dashpot (LAMMPS style, the default);
        ``spring``: on the spring alone, the dashpot dropped while sliding (LIGGGHTS 3.8
        ``tangential history``).
    """

    model: str = "hooke"
    kn: float = 1.0e6
    kt: float = 1.0e6 * 2.0 * 0.75 / 1.75
    youngs_modulus: float = 5.0e7
    poisson_ratio: float = 0.25
    restitution: float = 0.5
    friction: float = 0.5
    wall_friction: float = 0.5
    rolling_friction: float = 0.0
    tangential_cap: str = "total"

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise CaseError(f"contact.model: '{self.model}' is not one of {sorted(MODELS)}")
        if self.tangential_cap not in TANGENTIAL_CAPS:
            raise CaseError(f"contact.tangential_cap: '{self.tangential_cap}' is not one of "
                            f"{sorted(TANGENTIAL_CAPS)}")
        for name in ("kn", "kt", "youngs_modulus"):
            value = getattr(self, name)
            if not value > 0.0:
                raise CaseError(f"contact.{name}: stiffness must be > 0 (got {value})")
        if not 0.0 < self.restitution <= 1.0:
            raise CaseError(f"contact.restitution: must be in (0, 1] (got {self.restitution})")
        if self.friction < 0.0 or self.wall_friction < 0.0 or self.rolling_friction < 0.0:
            raise CaseError("contact.friction: friction coefficients must be >= 0")

    @classmethod
    def from_case(cls, contact: Any, rolling_friction: float | None = None) -> ContactLaw:
        """From a case's ``[contact]`` table (``rolling_friction`` overrides the case's, if any)."""
        if rolling_friction is None:
            rolling_friction = float(getattr(contact, "rolling_friction", 0.0) or 0.0)
        return cls(model=contact.model, kn=contact.normal_stiffness, kt=contact.kt,
                   youngs_modulus=contact.youngs_modulus, poisson_ratio=contact.poisson_ratio,
                   restitution=contact.restitution, friction=contact.friction,
                   wall_friction=contact.mu_wall, rolling_friction=rolling_friction,
                   tangential_cap=str(getattr(contact, "tangential_cap", "total")))

    @property
    def code(self) -> int:
        """Kernel code of :attr:`model` (0 Hooke, 1 Hertz)."""
        return MODELS[self.model]

    @property
    def cap_code(self) -> int:
        """Kernel code of :attr:`tangential_cap` (0 total, 1 spring)."""
        return TANGENTIAL_CAPS[self.tangential_cap]

    @property
    def e_star(self) -> float:
        """Effective Young's modulus of two equal materials, Pa (:func:`effective_youngs_modulus`)."""
        return effective_youngs_modulus(self.youngs_modulus, self.poisson_ratio)

    @property
    def g_star(self) -> float:
        """Effective shear modulus of two equal materials, Pa (:func:`effective_shear_modulus`)."""
        return effective_shear_modulus(self.youngs_modulus, self.poisson_ratio)

    @property
    def zeta(self) -> float:
        """Damping ratio of the linear dashpot, :func:`damping_ratio` of :attr:`restitution`."""
        return damping_ratio(self.restitution)

    @property
    def damping(self) -> float:
        """Kernel damping parameter: zeta (Hooke) or ``-2 sqrt(5/6) beta`` (Hertz, LIGGGHTS)."""
        if self.model == "hooke":
            return self.zeta
        return hertz_damping_factor(self.restitution)

    def kernel_args(self) -> tuple[int, float, float, float, float, float]:
        """``(model, kn, kt, damping, e_star, g_star)`` for the contact kernels."""
        return self.code, self.kn, self.kt, self.damping, self.e_star, self.g_star

    def dashpot(self, m_eff: float) -> tuple[float, float]:
        """Hooke dashpots ``(c_n, c_t) = 2 zeta sqrt(k m*)`` (N s/m) for an effective mass (kg)."""
        return 2.0 * self.zeta * math.sqrt(self.kn * m_eff), 2.0 * self.zeta * math.sqrt(self.kt * m_eff)

    def contact_duration(self, m_eff: float, r_eff: float, speed: float) -> float:
        """Contact duration (s) for effective mass (kg), radius (m) and impact speed (m/s)."""
        if self.model == "hooke":
            return contact_duration_hooke(self.kn, m_eff, self.restitution)
        return contact_duration_hertz(self.e_star, r_eff, m_eff, speed)

    def shortest_contact_duration(self, masses: Sequence[float] | npt.ArrayLike,
                                  radii: Sequence[float] | npt.ArrayLike, speed: float) -> float:
        """t_c (s) of the step rule: two of the lightest bodies and two of the smallest spheres.

        Parameters
        ----------
        masses : array
            Body masses, kg (only the smallest counts: ``m* = m_min / 2``).
        radii : array
            Sphere radii, m (``R* = r_min / 2``; Hertz only).
        speed : float
            Impact speed, m/s (:func:`impact_speed`; Hertz only).
        """
        m = np.asarray(masses, dtype=np.float64)
        r = np.asarray(radii, dtype=np.float64)
        m_min = float(m.min()) if m.size else 1.0
        r_min = float(r.min()) if r.size else 1.0
        return self.contact_duration(effective_mass(m_min, m_min), 0.5 * r_min, speed)
