"""The simulated vehicle: RK4 integration of eqs. (1)-(2) with a zero-order hold on tau, attitude
as a unit quaternion, and the INS measurement model (seeded additive Gaussian noise per channel).

The plant integrates s = [p; q; nu] with the one RK4 (:class:`~auv_hil.sim.integrator.QuatRK4`):
a hull that pitches through the vertical or rolls through full turns is simulated like any other
motion. Euler
angles are outputs only: ``Plant.x`` is the 12-state [eta; nu] the rest of the code reads (NED
m, rad; body FRD m/s, rad/s), with phi, psi in (-pi, pi] and theta in [-pi/2, pi/2], as an INS
reports them. Non-finite states or wrenches raise :class:`~auv_hil.errors.NumericalError` and
are never integrated.
"""

from __future__ import annotations

import math

import numpy as np

from auv_hil.errors import NumericalError
from auv_hil.model.current import Current
from auv_hil.model.dynamics import Model
from auv_hil.model.kinematics import Rquat
from auv_hil.model.rk4 import Q, euler_state, quat_state
from auv_hil.sim.integrator import QuatRK4


class Plant:
    """The vehicle's true state advanced at the physics step ``dt`` (s) under a current, from
    the initial pose eta0 (NED m, zyx Euler rad) and velocity nu0 (body FRD m/s, rad/s).

    ``kernels`` picks the compiled kernel (default) or the numpy reference
    (:class:`~auv_hil.sim.integrator.QuatRK4`). The sea surface is at NED z ``surface_z`` (m;
    -inf: none): there the hull floats (``auv_hil.model.dynamics.submerged_fraction``), and
    :attr:`surface_s` counts the time its hull spent breaking the surface.
    """

    def __init__(self, model: Model, current: Current, dt: float, eta0: np.ndarray,
                 nu0: np.ndarray, kernels: str = "compiled",
                 surface_z: float = -math.inf) -> None:
        if not dt > 0:
            raise ValueError(f"physics step must be > 0, got {dt}")
        if not (surface_z == -math.inf or math.isfinite(surface_z)):
            raise ValueError(f"surface_z must be finite or -inf, got {surface_z}")
        self.model, self.current, self.dt = model, current, dt
        self.surface_z = float(surface_z)
        self._s0 = quat_state(np.concatenate((np.asarray(eta0, float), np.asarray(nu0, float))))
        self.rk4 = QuatRK4(model, current, kernels, surface_z)
        self.reset()

    @classmethod
    def for_scenario(cls, sc, model: Model, kernels: str = "compiled") -> Plant:
        """The plant of a scenario (``auv_hil.model.scenario.Scenario``): its current, physics
        step, initial state and sea surface."""
        return cls(model, sc.current, sc.dt, sc.eta0, sc.nu0, kernels, sc.surface_z)

    def reset(self) -> None:
        """Back to the initial state at t = 0."""
        self._set(self._s0.copy())
        self.t = 0.0
        self.steps = 0
        self.surface_s = 0.0

    @property
    def broach_z(self) -> float:
        """NED z (m) of the CB above which the hull breaks the surface (``QuatRK4.broach_z``)."""
        return self.rk4.broach_z

    @property
    def at_surface(self) -> bool:
        """Whether the hull breaks the surface."""
        return self.s[2] < self.broach_z

    def _set(self, s: np.ndarray) -> None:
        self.s = s
        self.x = euler_state(s)

    @property
    def eta(self) -> np.ndarray:
        """[x y z phi theta psi] (NED m, rad), the Euler angles of :attr:`q`."""
        return self.x[:6]

    @property
    def nu(self) -> np.ndarray:
        """[u v w p q r] (body FRD m/s, rad/s)."""
        return self.x[6:]

    @property
    def q(self) -> np.ndarray:
        """The attitude as the unit quaternion [eta, eps1, eps2, eps3] body -> NED (a copy)."""
        return self.s[Q].copy()

    @property
    def R(self) -> np.ndarray:
        """Rotation body -> NED, R(q) (Fossen 2011, eq. 2.72)."""
        return Rquat(self.s[Q])

    def step(self, tau: np.ndarray, n: int = 1) -> None:
        """Advance n physics steps holding the wrench tau = [X Y Z K M N] (N, N m)."""
        tau = np.asarray(tau, float)
        if tau.shape != (6,) or not np.all(np.isfinite(tau)):
            raise NumericalError(f"wrench must be 6 finite numbers, got {tau!r}")
        s, done = self.rk4.steps(self.s, tau, self.t, self.dt, n)
        self._set(s)
        if self.at_surface:
            self.surface_s += done * self.dt
        self.steps += done
        self.t = self.steps * self.dt
        if done < n:
            raise NumericalError(f"state became non-finite at t = {self.t:.3f} s "
                                 f"(last finite state {self.x!r})")


class INS:
    """INS measurement: true [eta; nu] plus seeded white Gaussian noise, sigma per channel. Its
    depth comes from a pressure sensor: with a surface at NED z ``surface_z`` (m) the measured z
    is never above it (the sensor reads one atmosphere there, never less)."""

    def __init__(self, sigma: np.ndarray, seed: int, enabled: bool = True,
                 surface_z: float = -math.inf) -> None:
        self.surface_z = float(surface_z)
        self.sigma = np.asarray(sigma, float)
        if self.sigma.shape != (12,) or np.any(self.sigma < 0) or not np.all(
                np.isfinite(self.sigma)):
            raise ValueError(f"INS sigma must be 12 finite non-negative numbers, got {sigma!r}")
        self.enabled = enabled and bool(np.any(self.sigma > 0))
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    @classmethod
    def for_scenario(cls, sc, seed: int | None = None) -> INS:
        """The INS of a scenario: its sigma, noise switch and surface; its seed unless given."""
        return cls(sc.ins_sigma, sc.seed if seed is None else seed, sc.ins_noise, sc.surface_z)

    def measure(self, x: np.ndarray) -> np.ndarray:
        """A noisy copy of the 12-state x."""
        if self.enabled:
            y = x + self.sigma * self.rng.standard_normal(12)
        else:
            y = np.array(x, float)
        if y[2] < self.surface_z:
            y[2] = self.surface_z
        return y


def hold_and_step(plant: Plant, tau_prev: np.ndarray, tau: np.ndarray, substeps: int,
                  delay_steps: int) -> None:
    """Advance one control period: ``delay_steps`` physics steps of tau_prev, then tau."""
    d = min(max(delay_steps, 0), substeps)
    if d:
        plant.step(tau_prev, d)
    plant.step(tau, substeps - d)
