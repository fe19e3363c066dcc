"""Physical constants and unit conversions: each defined here once, for the whole package.

Inside armtrack every quantity is SI (docs/conventions.md): m/s^2, rad/s, tesla, seconds. The
factors below turn the units that devices, files and people use into SI; multiply to convert
into SI, divide to convert out of it.
"""

from __future__ import annotations

import math

#: standard gravity, m/s^2 (CGPM 1901; local gravity differs by up to 0.5 %: calibrate takes --gravity)
STANDARD_GRAVITY = 9.80665
#: one g of specific force, and one milli-g, in m/s^2
G = STANDARD_GRAVITY
MILLI_G = STANDARD_GRAVITY / 1000.0
MICRO_G = STANDARD_GRAVITY * 1e-6
#: one degree in radians
DEG = math.pi / 180.0
#: magnetic flux density: one gauss, one microtesla, one nanotesla, in tesla
GAUSS = 1e-4
MICROTESLA = 1e-6
NANOTESLA = 1e-9
#: the vacuum permeability over 4 pi, T m / A (mu_0 / 4 pi; the SI's since 2019 differs by 5e-10)
MU0_OVER_4PI = 1e-7
