"""Contact law parameters and the contact-duration time step rule.

References
----------
Thesis appendix A.3.4 (Voigt model). Restitution/damping and contact duration of a
linear spring-dashpot: zeta = -ln e / sqrt(pi^2 + ln^2 e),
t_c = pi / sqrt(k/m - (c / 2m)^2). Hertz contact duration:
t_c = 2.87 (m_eff^2 / (R_eff E*^2 v))^(1/5) (Johnson 1985, Contact Mechanics, sect. 11.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coupler.errors import CaseError

__all__ = ["ContactLaw", "MODELS", "TANGENTIAL_CAPS", "damping_ratio", "contact_duration_hooke",
           "contact_duration_hertz"]

#: Contact models and their kernel codes.
MODELS = {"hooke": 0, "hertz": 1}

#: Coulomb cap variants and their kernel codes (see ``contact_kernels.contact_force``).
TANGENTIAL_CAPS = {"total": 0, "spring": 1}


def damping_ratio(restitution: float) -> float:
    """Damping ratio ``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` of a linear dashpot (e in (0, 1])."""
    log_e = math.log(restitution)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def contact_duration_hooke(kn: float, m_eff: float, restitution: float) -> float:
    """Contact duration (s) ``t_c = pi / sqrt(k/m - (c/2m)^2)``, ``c = 2 zeta sqrt(k m)``."""
    zeta = damping_ratio(restitution)
    return math.pi / (math.sqrt(kn / m_eff) * math.sqrt(1.0 - zeta**2))


def contact_duration_hertz(e_star: float, r_eff: float, m_eff: float, speed: float) -> float:
    """Elastic Hertz contact duration (s) at impact speed ``speed`` (m/s)."""
    return 2.87 * (m_eff**2 / (r_eff * e_star**2 * speed)) ** 0.2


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
    def from_case(cls, contact, rolling_friction: float | None = None) -> ContactLaw:  # noqa: ANN001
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
        return MODELS[self.model]

    @property
    def cap_code(self) -> int:
        """Kernel code of :attr:`tangential_cap` (0 total, 1 spring)."""
        return TANGENTIAL_CAPS[self.tangential_cap]

    @property
    def e_star(self) -> float:
        """Effective Young's modulus of two equal materials, E / (2 (1 - nu^2)), Pa."""
        return self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio**2))

    @property
    def g_star(self) -> float:
        """Effective shear modulus of two equal materials, E / (4 (2 - nu)(1 + nu)), Pa."""
        nu = self.poisson_ratio
        return self.youngs_modulus / (4.0 * (2.0 - nu) * (1.0 + nu))

    @property
    def damping(self) -> float:
        """Kernel damping parameter: zeta (Hooke) or -2 sqrt(5/6) beta (Hertz, LIGGGHTS)."""
        if self.model == "hooke":
            return damping_ratio(self.restitution)
        log_e = math.log(self.restitution)
        beta = log_e / math.sqrt(log_e**2 + math.pi**2)
        return -2.0 * math.sqrt(5.0 / 6.0) * beta

    def kernel_args(self) -> tuple[int, float, float, float, float, float]:
        """``(model, kn, kt, damping, e_star, g_star)`` for the contact kernels."""
        return self.code, self.kn, self.kt, self.damping, self.e_star, self.g_star

    def contact_duration(self, m_eff: float, r_eff: float, speed: float) -> float:
        """Contact duration (s) for effective mass (kg), radius (m) and impact speed (m/s)."""
        if self.model == "hooke":
            return contact_duration_hooke(self.kn, m_eff, self.restitution)
        return contact_duration_hertz(self.e_star, r_eff, m_eff, speed)
