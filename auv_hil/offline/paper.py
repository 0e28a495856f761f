"""Published results of Jimoh, Yue & Kucukdemiral (2023), Table 2 (RMSE of output - reference)."""

from __future__ import annotations

# controller -> scenario -> axis -> value (mm or mrad)
TABLE2: dict[str, dict[str, dict[str, float]]] = {
    "mpc1": {"no-current": dict(x_mm=80.5, y_mm=78.5, z_mm=0.7, phi_mrad=0.1, theta_mrad=0.6,
                                psi_mrad=1.8),
             "max-current": dict(x_mm=81.3, y_mm=77.6, z_mm=4.9, phi_mrad=8.3, theta_mrad=6.1,
                                 psi_mrad=8.0)},
    "mpc2": {"no-current": dict(x_mm=80.6, y_mm=78.7, z_mm=0.7, phi_mrad=0.2, theta_mrad=0.3,
                                psi_mrad=19.6),
             "max-current": dict(x_mm=101.1, y_mm=89.2, z_mm=41.4, phi_mrad=39.3,
                                 theta_mrad=12.8, psi_mrad=32.5)},
    "mpc3": {"no-current": dict(x_mm=79.6, y_mm=73.7, z_mm=0.2, phi_mrad=0.1, theta_mrad=0.05,
                                psi_mrad=2.3),
             "max-current": dict(x_mm=302.3, y_mm=301.4, z_mm=157.3, phi_mrad=3.2,
                                 theta_mrad=2.5, psi_mrad=6.4)},
}


def paper_rmse(controller: str, scenario: str) -> dict[str, float] | None:
    """The paper's RMSE row for a controller family and a built-in scenario, if published."""
    base = controller.split("-")[0]
    return TABLE2.get(base, {}).get(scenario)
