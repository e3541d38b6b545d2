"""WGS-84 earth model: ``omega_ie_n = OMEGA_IE [0, cos(lat), sin(lat)]`` and normal gravity.

Normal gravity on the ellipsoid (Somigliana)::

    g0(lat) = GE (1 + K sin^2 lat) / sqrt(1 - E2 sin^2 lat)

with the usual second-order height correction (NIMA TR8350.2 eq. 4-3)::

    g(lat, h) = g0 [1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2 / a^2]

Navigation frame n is East-North-Up, so ``g_n = [0, 0, -g]``.
"""
from __future__ import annotations

import math

import numpy as np

OMEGA_IE: float = 7.2921151467e-5  #: earth rotation rate [rad/s] (WGS-84)
A_WGS84: float = 6378137.0  #: semi-major axis [m]
F_WGS84: float = 1.0 / 298.257223563  #: flattening
E2_WGS84: float = F_WGS84 * (2.0 - F_WGS84)  #: first eccentricity squared
GM_WGS84: float = 3.986004418e14  #: [m^3/s^2]
GE_WGS84: float = 9.7803253359  #: normal gravity at the equator [m/s^2]
K_SOMIGLIANA: float = 0.00193185265241  #: Somigliana constant
M_WGS84: float = OMEGA_IE**2 * A_WGS84**2 * (A_WGS84 * (1 - F_WGS84)) / GM_WGS84


def check_latitude(lat_rad: float) -> None:
    """Raise ValueError unless ``|lat| <= 90 deg`` and finite."""
    if not np.isfinite(lat_rad) or abs(lat_rad) > math.pi / 2 + 1e-12:
        raise ValueError(f"latitude {math.degrees(lat_rad):.6g} deg is outside [-90, 90] deg")


def normal_gravity(lat_rad: float, height_m: float = 0.0) -> float:
    """Magnitude of WGS-84 normal gravity [m/s^2] at geodetic latitude [rad] and height [m]."""
    check_latitude(lat_rad)
    s2 = math.sin(lat_rad) ** 2
    g0 = GE_WGS84 * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2_WGS84 * s2)
    corr = 1.0 - 2.0 / A_WGS84 * (1.0 + F_WGS84 + M_WGS84 - 2.0 * F_WGS84 * s2) * height_m
    corr += 3.0 * height_m**2 / A_WGS84**2
    return g0 * corr


def g_n(lat_rad: float, height_m: float = 0.0) -> np.ndarray:
    """Gravity vector in ENU, shape (3,), [m/s^2]: ``[0, 0, -g]``."""
    return np.array([0.0, 0.0, -normal_gravity(lat_rad, height_m)])


def omega_ie_n(lat_rad: float) -> np.ndarray:
    """Earth rate resolved in ENU, shape (3,), [rad/s]."""
    check_latitude(lat_rad)
    return OMEGA_IE * np.array([0.0, math.cos(lat_rad), math.sin(lat_rad)])


def radii(lat_rad: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature (R_M, R_N) [m]."""
    s2 = math.sin(lat_rad) ** 2
    rn = A_WGS84 / math.sqrt(1.0 - E2_WGS84 * s2)
    rm = rn * (1.0 - E2_WGS84) / (1.0 - E2_WGS84 * s2)
    return rm, rn


def ecef_position(lat_rad: float, lon_rad: float, height_m: float) -> np.ndarray:
    """ECEF position [m], shape (3,), of a geodetic point."""
    _, rn = radii(lat_rad)
    cl, sl = math.cos(lat_rad), math.sin(lat_rad)
    return np.array([
        (rn + height_m) * cl * math.cos(lon_rad),
        (rn + height_m) * cl * math.sin(lon_rad),
        (rn * (1.0 - E2_WGS84) + height_m) * sl,
    ])


def C_en(lat_rad: float, lon_rad: float) -> np.ndarray:
    """Rotation ENU -> ECEF, shape (3, 3): ``v_e = C_en @ v_n``."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    so, co = math.sin(lon_rad), math.cos(lon_rad)
    return np.array([
        [-so, -sl * co, cl * co],
        [co, -sl * so, cl * so],
        [0.0, cl, sl],
    ])
