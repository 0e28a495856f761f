"""The vehicle as data and the paper's equations: parameters, kinematics, dynamics, the LPV
model, the current, scenarios, and RK4 integration (numpy reference and compiled kernel)."""
