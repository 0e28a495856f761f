"""The simulated vehicle service: the 6-DOF plant behind a MAVLink link (``auv-hil plant``)."""
