"""Unit conversions used at the edges (CLI, YAML, reports); SI and radians inside.

``x_si = x_edge * <NAME>``: e.g. ``arw = arw_dpsh * DPSH`` [rad/sqrt(s)].
"""
from __future__ import annotations

import math

DEG: float = math.pi / 180.0                     #: degree -> rad
ARCSEC: float = DEG / 3600.0                     #: arcsecond -> rad
ARCMIN: float = DEG / 60.0                       #: arcminute -> rad
DPH: float = DEG / 3600.0                        #: deg/h -> rad/s
DPSH: float = DEG / 60.0                         #: deg/sqrt(h) -> rad/sqrt(s)
ARCSEC_PER_SQRT_H: float = ARCSEC / 60.0          #: arcsec/sqrt(h) -> rad/sqrt(s)
G0: float = 9.80665                              #: standard gravity [m/s^2], defines "g" and "ug"
UG: float = 1e-6 * G0                            #: micro-g -> m/s^2
MG: float = 1e-3 * G0                            #: milli-g -> m/s^2
UGPSHZ: float = UG                               #: ug/sqrt(Hz) -> m/s^2/sqrt(Hz)
MPSPSH: float = 1.0 / 60.0                       #: m/s/sqrt(h) -> m/s^2/sqrt(Hz)
PPM: float = 1e-6                                #: parts per million -> ratio
MM: float = 1e-3                                 #: millimetre -> m
UM: float = 1e-6                                 #: micrometre -> m
NS: float = 1e-9                                 #: nanosecond -> s
MS: float = 1e-3                                 #: millisecond -> s
