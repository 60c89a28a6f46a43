"""The paper's Figs 2-5 as PNG files (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np

__all__ = ["plot_all", "FIGURES"]

FIGURES = {
    "fig2_outputs.png": "Fig. 2: outputs x, y, phi against the set point",
    "fig3_thrusters.png": "Fig. 3: thrusters T1..T4 (commanded, and actual after fault and saturation)",
    "fig4_observation_errors.png": "Fig. 4: observation errors e = true velocity - xi",
    "fig5_sliding_surfaces.png": "Fig. 5: sliding surfaces s1..s3",
}


def _mark(ax, t_fault: float | None, t_detect: float | None) -> None:
    if t_fault is not None:
        ax.axvline(t_fault, color="tab:red", lw=0.8, ls="--", label="fault")
    if t_detect is not None:
        ax.axvline(t_detect, color="tab:purple", lw=0.8, ls=":", label="detected")


def plot_all(time: np.ndarray, columns: Mapping[str, np.ndarray], out_dir: str | Path,
             set_point: tuple[float, float, float], t_fault: float | None = None,
             t_detect: float | None = None, title: str = "") -> list[Path]:
    """Write the four figures into ``out_dir``; returns their paths. Missing columns are skipped."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = columns
    t = time
    paths: list[Path] = []

    def save(fig, name: str) -> None:
        fig.suptitle(f"{FIGURES[name]}" + (f" - {title}" if title else ""), fontsize=10)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    # Fig. 2: outputs
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (var, ref, unit, scale) in zip(axs, [("x", set_point[0], "m", 1.0), ("y", set_point[1], "m", 1.0),
                                                  ("phi", set_point[2], "deg", 180 / math.pi)]):
        if f"plant.{var}" in c:
            ax.plot(t, c[f"plant.{var}"] * scale, label=var)
        ax.axhline(ref * scale, color="k", lw=0.8, ls="--", label=f"{var}_ref")
        _mark(ax, t_fault, t_detect)
        ax.set_ylabel(f"{var} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    save(fig, "fig2_outputs.png")

    # Fig. 3: thrusters
    fig, axs = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    for j, ax in enumerate(axs, start=1):
        if f"controller.T{j}" in c:
            ax.plot(t, c[f"controller.T{j}"], label=f"T{j} commanded")
        if f"plant.T{j}_actual" in c:
            ax.plot(t, c[f"plant.T{j}_actual"], lw=0.9, ls="--", label=f"T{j} actual")
        _mark(ax, t_fault, t_detect)
        ax.set_ylabel(f"T{j} [N]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    save(fig, "fig3_thrusters.png")

    # Fig. 4: observation errors
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for k, (ax, v, unit) in enumerate(zip(axs, ("x_dot", "y_dot", "phi_dot"), ("m/s", "m/s", "rad/s")), start=1):
        if f"plant.{v}" in c and f"controller.xi{k}" in c:
            ax.plot(t, c[f"plant.{v}"] - c[f"controller.xi{k}"], label=f"e{k} = {v} - xi{k}")
        _mark(ax, t_fault, t_detect)
        ax.set_ylabel(f"e{k} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    save(fig, "fig4_observation_errors.png")

    # Fig. 5: sliding surfaces
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for k, ax in enumerate(axs, start=1):
        if f"controller.s{k}" in c:
            ax.plot(t, c[f"controller.s{k}"], label=f"s{k}")
        _mark(ax, t_fault, t_detect)
        ax.set_ylabel(f"s{k}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    save(fig, "fig5_sliding_surfaces.png")
    return paths
