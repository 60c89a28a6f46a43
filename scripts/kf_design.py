"""The design table of the controller's Kalman filter (controller_c/README.md, "Choice of q"):
for the per-axis triple-integrator model [position, velocity, disturbance] with a white
disturbance rate of density q, measured every h with white noise of std sigma, the steady-state
filter's bandwidth, the noise-induced std of its disturbance estimate (in thrust units of the
detection residual) and the time its disturbance estimate takes to reach 50 % of a step.

    .venv/bin/python scripts/kf_design.py
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sl

P1, P6, D_A, COS_A = 3000.0, 1000.0, 1.3 * math.sin(math.pi / 4), math.cos(math.pi / 4)


def steady_gain(h: float, sigma: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    F = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    Q = q * np.array([[h**5 / 20, h**4 / 8, h**3 / 6], [h**4 / 8, h**3 / 3, h**2 / 2], [h**3 / 6, h**2 / 2, h]])
    P = sl.solve_discrete_are(F.T, np.array([[1.0], [0.0], [0.0]]), Q, np.array([[sigma**2]]))
    K = P[:, 0] / (P[0, 0] + sigma**2)
    return F, K


def noise_std_of_d(h: float, sigma: float, q: float) -> float:
    """std of d_hat when the true disturbance is constant: e+ = (I - K H) F e - K n."""
    F, K = steady_gain(h, sigma, q)
    A = (np.eye(3) - np.outer(K, [1.0, 0.0, 0.0])) @ F
    X = sl.solve_discrete_lyapunov(A, np.outer(K, K) * sigma**2)
    return float(math.sqrt(X[2, 2]))


def t50(h: float, sigma: float, q: float) -> float:
    """Time for d_hat to reach half of a unit step of the true disturbance (noise-free)."""
    F, K = steady_gain(h, sigma, q)
    x, xt = np.zeros(3), np.array([0.0, 0.0, 1.0])
    for k in range(100000):
        x, xt = F @ x, F @ xt
        x = x + K * (xt[0] - x[0])
        if x[2] >= 0.5:
            return (k + 1) * h
    return math.inf


def main() -> None:
    h = 0.01
    rows = [("x, y", 0.02, 0.01, P1 / COS_A), ("x, y", 0.02, 0.1, P1 / COS_A),
            ("yaw", math.radians(0.1), 0.1, P6 / D_A), ("yaw", math.radians(0.5), 0.1, P6 / D_A)]
    print("| axis | sigma | q | omega [1/s] | noise of d_hat [N] | 50 % of a step [s] |")
    print("|---|---|---|---|---|---|")
    for axis, sigma, q, to_thrust in rows:
        omega = (q / (sigma**2 * h)) ** (1 / 6)
        print(f"| {axis} | {sigma:.4g} | {q:g} | {omega:.1f} | {noise_std_of_d(h, sigma, q) * to_thrust:.0f} "
              f"| {t50(h, sigma, q):.2f} |")


if __name__ == "__main__":
    main()
