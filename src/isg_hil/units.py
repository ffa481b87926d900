"""Unit factors used in more than one place."""

import math

RPM = math.pi / 30.0          # rad/s per rpm
KMH = 1.0 / 3.6               # m/s per km/h
