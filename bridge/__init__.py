"""The controller service: a predictive controller behind a MAVLink link (``auv-hil bridge``)."""
