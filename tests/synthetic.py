"""Synthetic robot descriptions with any number of tubes, for tests."""

from __future__ import annotations

from ctr_description import Robot, robot_from_dict


def make_robot(n: int = 3, kappa: float | list[float] = 15.0, curved_fraction: float = 0.5,
               full_range: bool = True, E: list[float] | None = None) -> Robot:
    """n nested tubes, inner -> outer; lengths 0.3, 0.25, ... m; exposed range [0, L_i] if full_range."""
    tubes = []
    kap = kappa if isinstance(kappa, list) else [kappa] * n
    for i in range(n):
        length = 0.30 - 0.04 * i
        tubes.append({
            "name": f"t{i + 1}",
            "length": length,
            "curved_length": curved_fraction * length if curved_fraction < 1 else length,
            "inner_diameter": 0.0005 + 0.0006 * i,
            "outer_diameter": 0.0008 + 0.0006 * i,
            "youngs_modulus": (E[i] if E else 6e10),
            "shear_modulus": 2.3e10,
            "precurvature": kap[i],
        })
    limits = {"exposed_length": [[0.0, t["length"]] for t in tubes] if full_range
              else [[0.0, 0.08 - 0.01 * i] for i in range(n)],
              "rotation": [None] * n, "min_tip_gap": 1e-4, "min_carriage_gap": 0.0}
    return robot_from_dict({"name": f"synthetic_{n}", "tubes": tubes, "joint_limits": limits})
