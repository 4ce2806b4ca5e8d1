"""Cross-section library for the 3D Euler-Bernoulli beam element.

Local section axes: ``y`` and ``z`` span the section, ``x`` is the beam axis.
``b`` is the extent along local ``y``, ``h`` the extent along local ``z``.

Properties (SI units):

* ``A``  area, ``Iy = integral z^2 dA`` (bending about y), ``Iz = integral y^2 dA``;
* ``J``  Saint-Venant torsion constant (torque ``T = G J theta'``);
* ``Ip = Iy + Iz`` polar second moment (rotary inertia of torsion);
* ``points`` the ``N_POINTS`` stress recovery points (y, z) on the outer
  contour and ``torsion_factor`` the torsional shear per unit torque there,
  ``tau = T * torsion_factor``.

Every kind has the same number of recovery points, ``N_POINTS = 8``:

* rectangle / rect_tube: the 4 outer corners (+y+z, -y+z, -y-z, +y-z), then the
  4 mid-sides (+y, +z, -y, -z).  The corners carry the largest bending stress;
  the mid-sides carry the largest Saint-Venant shear of the solid rectangle
  (whose shear vanishes at the corners).
* circle / tube: 8 points on the outer circumference at angles k*45 deg from +y.

Torsion formulas:

* rectangle: exact Saint-Venant series solution (Timoshenko & Goodier,
  *Theory of Elasticity*, 3rd ed., sec. 109), long side ``a``, short side ``c``::

      J = a c^3 / 3 * (1 - 192 c / (pi^5 a) * sum_{n odd} tanh(n pi a / 2c) / n^5)
      tau(mid long side)  = T c / J * (1 - 8/pi^2 * sum_{n odd} 1 / (n^2 cosh(n pi a / 2c)))
      tau(mid short side) = T c / J * 8/pi^2 * sum_{n odd} (-1)^((n-1)/2) tanh(n pi a / 2c) / n^2
      tau(corner) = 0

  (reproduces Roark's table: a/c = 1: J = 0.141 a c^3, tau_max = T / (0.208 a c^2)).
* rect_tube (uniform wall t): Bredt's thin-walled formula on the wall mid-line,
  ``J = 4 Am^2 t / pm``, ``Am = (b-t)(h-t)``, ``pm = 2 (b-t + h-t)``,
  ``tau = T / (2 Am t)`` (uniform).
* circle / tube: the polar moment is exact, ``J = Ip``, ``tau = T r_o / J`` at the
  outer radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import zeta

N_POINTS = 8
"""Number of stress recovery points of every section kind."""

SECTION_DIMS = {
    "rectangle": ("b", "h"),
    "rect_tube": ("b", "h", "t"),
    "circle": ("d",),
    "tube": ("d", "t"),
}

_N_SERIES = 20  # odd terms n = 1, 3, ..., 39 of the exponentially converging remainders
_CATALAN = 0.915965594177219015054603514932


@dataclass(frozen=True, eq=False)
class Section:
    """Beam cross-section properties, see the module docstring for the formulas.

    Compared and hashed by identity (it holds arrays), so it can key a cache.
    """

    kind: str
    dims: dict
    A: float
    Iy: float
    Iz: float
    J: float
    Ip: float
    points: np.ndarray
    torsion_factor: np.ndarray


def _rectangle_torsion(b: float, h: float):
    """Saint-Venant torsion of a solid b x h rectangle (series solution).

    Returns ``J`` and the shear per unit torque at the middle of the faces
    z = +-h/2 (length b) and of the faces y = +-b/2 (length h).  The slowly
    converging parts of the series are summed in closed form
    (sum_{n odd} 1/n^5 = 31/32 zeta(5), sum_{n odd} (-1)^((n-1)/2)/n^2 = Catalan's
    constant), the remainders decay like exp(-n pi a / c).
    """
    a, c = max(b, h), min(b, h)
    n = np.arange(1, 2 * _N_SERIES, 2, dtype=float)
    q = np.exp(-n * np.pi * a / c)                # exp(-2x), x = n pi a / (2c)
    one_minus_tanh = 2.0 * q / (1.0 + q)
    sech = 2.0 * np.sqrt(q) / (1.0 + q)
    sign = (-1.0) ** ((n - 1) // 2)
    sum_tanh_n5 = 31.0 / 32.0 * zeta(5.0) - np.sum(one_minus_tanh / n**5)
    J = a * c**3 / 3.0 * (1.0 - 192.0 * c / (np.pi**5 * a) * sum_tanh_n5)
    tau_long = c / J * (1.0 - 8.0 / np.pi**2 * np.sum(sech / n**2))
    tau_short = c / J * 8.0 / np.pi**2 * (_CATALAN - np.sum(sign * one_minus_tanh / n**2))
    if b >= h:  # the faces z = +-h/2 (length b) are the long sides
        return J, tau_long, tau_short
    return J, tau_short, tau_long


def _box_points(b: float, h: float) -> np.ndarray:
    """The 4 corners then the 4 mid-sides (+y, +z, -y, -z) of a b x h box."""
    y, z = b / 2.0, h / 2.0
    return np.array([[y, z], [-y, z], [-y, -z], [y, -z],
                     [y, 0.0], [0.0, z], [-y, 0.0], [0.0, -z]])


def _circle_points(d: float) -> np.ndarray:
    """``N_POINTS`` points on the circle of diameter d, from +y counter-clockwise."""
    phi = 2.0 * np.pi * np.arange(N_POINTS) / N_POINTS
    return 0.5 * d * np.column_stack([np.cos(phi), np.sin(phi)])


def _check_dims(kind: str, dims: dict) -> None:
    """Raise ValueError for an unknown kind, missing/unknown/non-positive dims or a too thick wall."""
    if kind not in SECTION_DIMS:
        raise ValueError(f"unknown section kind {kind!r}; expected one of {sorted(SECTION_DIMS)}")
    expected = SECTION_DIMS[kind]
    missing = [k for k in expected if k not in dims]
    unknown = [k for k in dims if k not in expected]
    if missing or unknown:
        raise ValueError(f"section {kind!r} needs dimensions {expected}; "
                         f"missing {missing}, unknown {unknown}")
    for k in expected:
        v = dims[k]
        if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
            raise ValueError(f"section {kind!r}: dimension {k} = {v!r} must be a positive finite number")
    if "t" in dims:
        for k in expected[:-1]:
            if 2.0 * dims["t"] >= dims[k]:
                raise ValueError(f"section {kind!r}: wall thickness t = {dims['t']!r} too large, "
                                 f"needs 2*t < {k} = {dims[k]!r}")


def make_section(kind: str, **dims) -> Section:
    """Build a Section of the given kind from its dimensions [m].

    rectangle: b, h;  rect_tube: b, h, t (outer dimensions, uniform wall);
    circle: d;  tube: d, t (outer diameter, wall).
    Raises ValueError naming the offending dimension and its value.
    """
    _check_dims(kind, dims)
    dims = {k: float(v) for k, v in dims.items()}
    if kind in ("rectangle", "rect_tube"):
        b, h = dims["b"], dims["h"]
        points = _box_points(b, h)
        if kind == "rectangle":
            A, Iy, Iz = b * h, b * h**3 / 12.0, h * b**3 / 12.0
            J, tau_zface, tau_yface = _rectangle_torsion(b, h)
            factor = np.array([0.0] * 4 + [tau_yface, tau_zface] * 2)
        else:
            t = dims["t"]
            bi, hi = b - 2.0 * t, h - 2.0 * t
            A = b * h - bi * hi
            Iy = (b * h**3 - bi * hi**3) / 12.0
            Iz = (h * b**3 - hi * bi**3) / 12.0
            Am = (b - t) * (h - t)
            J = 4.0 * Am**2 * t / (2.0 * (b - t + h - t))
            factor = np.full(N_POINTS, 1.0 / (2.0 * Am * t))
    else:
        d = dims["d"]
        di = d - 2.0 * dims["t"] if kind == "tube" else 0.0
        A = np.pi * (d**2 - di**2) / 4.0
        Iy = Iz = np.pi * (d**4 - di**4) / 64.0
        J = 2.0 * Iy
        points = _circle_points(d)
        factor = np.full(N_POINTS, 0.5 * d / J)
    points.setflags(write=False)
    factor.setflags(write=False)
    return Section(kind=kind, dims=dims, A=float(A), Iy=float(Iy), Iz=float(Iz), J=float(J),
                   Ip=float(Iy + Iz), points=points, torsion_factor=factor)
