"""auv-hil: MAVLink hardware-in-the-loop bridge for AUV dynamic positioning.

The library holds the vehicle model (Fossen 2011), the ocean current, the plant integrator, the
three predictive controllers of Jimoh, Yue & Kucukdemiral (2023) and the wire/transport layer that
the ``plant_sim`` and ``bridge`` services share.
"""

__version__ = "0.1.0"
