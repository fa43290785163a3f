"""twolink: hybrid simulation and control of the two-link hopping robot.

Reproduces and extends *Control of a Two-Link Robot to Achieve Sliding and
Hopping Gaits*. Units are SI throughout (m, kg, s, rad, N, N·m).
"""

__version__ = "0.1.0"
