"""The simulator as a library: one RK4 on the unit-quaternion plant (:mod:`.integrator`), the
vehicle with its INS (:mod:`.plant`) and the delay predictor (:mod:`.predictor`). The services
(``plant_sim``, ``bridge``) and the in-process loops (``auv_hil.offline``) all run these."""
