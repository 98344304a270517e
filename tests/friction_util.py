"""The box-LCP of the friction solver (plants.arm.solve_friction, its compiled copy in
plants.arm_physics) as the tests pose it: a random problem and scipy's reference solution."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize


def random_box_qp(rng: np.random.Generator, n: int = 6):
    """A random SPD ``W`` (n x n), free velocity ``u`` and friction bounds ``c`` >= 0."""
    G = rng.normal(size=(n, n))
    W = G @ G.T + 0.2 * np.eye(n)
    u = rng.normal(size=n)
    c = np.abs(rng.normal(size=n)) * rng.choice([0.1, 1.0, 3.0])
    return W, u, c


def box_qp_reference(W: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """λ of the dual box QP min ½λᵀWλ − λᵀu, |λ| ≤ c, by scipy's bounded quasi-Newton solver."""
    res = minimize(lambda x: 0.5 * x @ W @ x - x @ u, np.zeros(len(u)), jac=lambda x: W @ x - u,
                   bounds=list(zip(-c, c)), method="L-BFGS-B",
                   options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10000})
    return res.x
