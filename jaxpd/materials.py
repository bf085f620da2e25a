"""Elastic-brittle materials, the bond-based PD constants and wave speeds (SI units)."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require_positive, require_range

#: Poisson's ratio fixed by bond-based peridynamics in 2D.
PD_POISSON = 1.0 / 3.0


def _as_array(value):
    """A material constant as an array: host float64 numpy for numbers, traced values as they are."""
    return value if isinstance(value, jax.Array) else np.asarray(value, float)


class Material(eqx.Module):
    """An isotropic, linear-elastic, brittle material.

    Every field is an array (host float64 for numbers) so a material can be vmapped over or
    differentiated, under ``jax.jit`` and ``eqx.filter_jit`` alike.

    **Arguments**

    - ``E``: Young's modulus (Pa).
    - ``nu``: Poisson's ratio, in (-1, 0.5). Bond-based PD always uses 1/3 (see :func:`micromodulus`).
    - ``rho``: mass density (kg/m³).
    - ``G_c``: critical energy release rate (J/m²).
    - ``thickness``: plate thickness h (m).
    """

    E: jnp.ndarray = eqx.field(converter=_as_array)
    nu: jnp.ndarray = eqx.field(converter=_as_array)
    rho: jnp.ndarray = eqx.field(converter=_as_array)
    G_c: jnp.ndarray = eqx.field(converter=_as_array)
    thickness: jnp.ndarray = eqx.field(converter=_as_array)

    def __check_init__(self):
        require_positive("E", self.E, "Pa")
        require_range("nu", self.nu, -1.0, 0.5)
        require_positive("rho", self.rho, "kg/m^3")
        require_positive("G_c", self.G_c, "J/m^2")
        require_positive("thickness", self.thickness, "m")

    def replace(self, **changes) -> "Material":
        """A copy with some fields changed, e.g. ``mat.replace(G_c=150.0)``."""
        fields = dict(E=self.E, nu=self.nu, rho=self.rho, G_c=self.G_c, thickness=self.thickness)
        fields.update(changes)
        return Material(**fields)


def _preset(E, nu, rho, G_c, thickness=1e-3):
    return Material(E=E, nu=nu, rho=rho, G_c=G_c, thickness=thickness)


def duran50(thickness: float = 1e-3) -> Material:
    """Duran 50 borosilicate glass (paper Table 1): E 65 GPa, ρ 2235 kg/m³, G_c 204 J/m²."""
    return _preset(65e9, PD_POISSON, 2235.0, 204.0, thickness)


def soda_lime(thickness: float = 1e-3) -> Material:
    """Soda-lime glass (paper Table 1): E 72 GPa, ρ 2440 kg/m³, G_c 135 J/m²."""
    return _preset(72e9, PD_POISSON, 2440.0, 135.0, thickness)


def maraging_steel(thickness: float = 1e-3) -> Material:
    """Maraging steel 18Ni(300) of the Kalthoff–Winkler test: E 190 GPa, ρ 8000 kg/m³, G_c 22170 J/m².

    ν is 1/3 (bond-based PD) rather than the measured 0.3, so PD and XFEM share one stiffness.
    """
    return _preset(190e9, PD_POISSON, 8000.0, 22170.0, thickness)


#: The built-in materials by name.
PRESETS = {"duran50": duran50, "soda_lime": soda_lime, "maraging_steel": maraging_steel}


def micromodulus(material: Material, horizon) -> jnp.ndarray:
    """Plane-stress PMB micromodulus c0 = 6E / (π h δ³ (1 − ν)) with ν = 1/3, i.e. 9E/(π h δ³) (N/m⁶).

    ``horizon`` is δ (m).
    """
    return 6.0 * material.E / (math.pi * material.thickness * horizon**3 * (1.0 - PD_POISSON))


def critical_stretch(material: Material, horizon) -> jnp.ndarray:
    """Critical stretch s_c = sqrt(4π G_c / (9 E δ)) (dimensionless); ``horizon`` is δ (m)."""
    return jnp.sqrt(4.0 * math.pi * material.G_c / (9.0 * material.E * horizon))


def fracture_energy(material: Material, s_c, horizon) -> jnp.ndarray:
    """G_c = 9 E δ s_c² / (4π) (J/m²): the fracture energy a critical stretch ``s_c`` implies,
    the inverse of :func:`critical_stretch`; ``horizon`` is δ (m)."""
    return 9.0 * material.E * horizon * jnp.asarray(s_c) ** 2 / (4.0 * math.pi)


def longitudinal_speed(material: Material, plane_stress: bool = True):
    """P-wave speed of the continuum, c_L = sqrt(C11/ρ) (m/s); C11 = E/(1−ν²) in plane stress."""
    E, nu, rho = material.E, material.nu, material.rho
    c11 = E / (1 - nu**2) if plane_stress else E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))
    return jnp.sqrt(c11 / rho)


def shear_speed(material: Material):
    """Shear-wave speed c_S = sqrt(E / (2 (1 + ν) ρ)) (m/s)."""
    return jnp.sqrt(material.E / (2 * (1 + material.nu) * material.rho))


def rayleigh_speed(material: Material, plane_stress: bool = True) -> float:
    """Rayleigh-wave speed c_R (m/s): the root of the exact Rayleigh equation (host, float)."""
    cl = float(longitudinal_speed(material, plane_stress))
    cs = float(shear_speed(material))
    k2 = (cs / cl) ** 2

    def rayleigh(xi):  # xi = (c/cs)^2 in (0, 1)
        return (2 - xi) ** 2 - 4 * np.sqrt(1 - xi) * np.sqrt(1 - k2 * xi)

    lo, hi = 1e-6, 1.0 - 1e-15
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if rayleigh(lo) * rayleigh(mid) <= 0:
            hi = mid
        else:
            lo = mid
    return cs * math.sqrt(0.5 * (lo + hi))
