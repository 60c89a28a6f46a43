"""The paper's Figs 2-5 as PNG files (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping

import numpy as np

if TYPE_CHECKING:  # matplotlib is imported when plotting, not with the package
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["plot_all", "FIGURES"]

FIGURES = {
    "fig2_outputs.png": "Fig. 2: outputs x, y, phi against the set point",
    "fig3_thrusters.png": "Fig. 3: thrusters T1..T4 (commanded, and actual after fault and saturation)",
    "fig4_observation_errors.png": "Fig. 4: observation errors e = true velocity - xi",
    "fig5_sliding_surfaces.png": "Fig. 5: sliding surfaces s1..s3",
}


def _mark(ax: Axes, t_fault: float | None, t_detect: float | None) -> None:
    if t_fault is not None:
        ax.axvline(t_fault, color="tab:red", lw=0.8, ls="--", label="fault")
    if t_detect is not None:
        ax.axvline(t_detect, color="tab:purple", lw=0.8, ls=":", label="detected")


def plot_all(time: np.ndarray, columns: Mapping[str, np.ndarray], out_dir: str | Path,
             set_point: tuple[float, float, float], t_fault: float | None = None,
             t_detect: float | None = None, title: str = "") -> list[Path]:
    """Write the four figures into ``out_dir``; returns their paths. Missing columns are skipped."""
    # scaled or subtracted columns may overflow (a run fed values near 1e308): plotted as they
    # come out, without a RuntimeWarning per figure on the user's terminal
    with np.errstate(over="ignore", invalid="ignore"):
        return _plot_all(time, columns, out_dir, set_point, t_fault, t_detect, title)


def _plot_all(time: np.ndarray, columns: Mapping[str, np.ndarray], out_dir: str | Path,
              set_point: tuple[float, float, float], t_fault: float | None, t_detect: float | None,
              title: str) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = columns
    t = time
    paths: list[Path] = []

    def save(fig: Figure, name: str) -> None:
        fig.suptitle(f"{FIGURES[name]}" + (f" - {title}" if title else ""), fontsize=10)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    zoom = None
    if t_fault is not None and len(t) and t[0] < t_fault < t[-1]:
        zoom = (max(t[0], t_fault - 2.0), min(t[-1], t_fault + 10.0))

    def figure(n: int, height: float, panel: Callable[[Axes, int], None], ylabel: Callable[[int], str],
               name: str, legend_loc: str) -> None:
        ncols = 2 if zoom else 1
        fig, axs = plt.subplots(n, ncols, figsize=(11 if zoom else 8, height), sharex="col", squeeze=False,
                                gridspec_kw={"width_ratios": [2, 1]} if zoom else None)
        for i in range(n):
            for j in range(ncols):
                ax = axs[i][j]
                panel(ax, i)
                _mark(ax, t_fault, t_detect)
                ax.grid(alpha=0.3)
                if j == 0:
                    ax.set_ylabel(ylabel(i))
                    if ax.get_legend_handles_labels()[0]:   # a panel whose columns were not recorded has none
                        ax.legend(loc=legend_loc, fontsize=8)
                else:
                    ax.set_xlim(*zoom)
                    lo, hi = np.searchsorted(t, zoom)
                    ys = [ln.get_ydata()[lo:hi] for ln in ax.get_lines() if len(ln.get_ydata()) == len(t)]
                    if ys:
                        y = np.concatenate(ys)
                        y = y[np.isfinite(y)]
                        if y.size:
                            pad = 0.05 * (float(y.max() - y.min()) or 1.0)
                            lim = (float(y.min()) - pad, float(y.max()) + pad)
                            if all(math.isfinite(v) for v in lim):  # matplotlib refuses infinite limits
                                ax.set_ylim(*lim)
        axs[-1][0].set_xlabel("time [s]")
        if zoom:
            axs[0][1].set_title(f"around the fault ({zoom[0]:g}-{zoom[1]:g} s)", fontsize=9)
            axs[-1][1].set_xlabel("time [s]")
        save(fig, name)

    refs = [("x", set_point[0], "m", 1.0), ("y", set_point[1], "m", 1.0), ("phi", set_point[2], "deg", 180 / math.pi)]

    def outputs(ax: Axes, i: int) -> None:
        var, ref, unit, scale = refs[i]
        if f"plant.{var}" in c:
            ax.plot(t, c[f"plant.{var}"] * scale, label=var)
        ax.axhline(ref * scale, color="k", lw=0.8, ls="--", label=f"{var}_ref")

    figure(3, 7, outputs, lambda i: f"{refs[i][0]} [{refs[i][2]}]", "fig2_outputs.png", "lower right")

    def thrusters(ax: Axes, i: int) -> None:
        j = i + 1
        if f"controller.T{j}" in c:
            ax.plot(t, c[f"controller.T{j}"], label=f"T{j} commanded")
        if f"plant.T{j}_actual" in c:
            ax.plot(t, c[f"plant.T{j}_actual"], lw=0.9, ls="--", label=f"T{j} actual")

    figure(4, 8, thrusters, lambda i: f"T{i + 1} [N]", "fig3_thrusters.png", "upper right")

    vel = (("x_dot", "m/s"), ("y_dot", "m/s"), ("phi_dot", "rad/s"))

    def obs_errors(ax: Axes, i: int) -> None:
        v, k = vel[i][0], i + 1
        if f"plant.{v}" in c and f"controller.xi{k}" in c:
            ax.plot(t, c[f"plant.{v}"] - c[f"controller.xi{k}"], label=f"e{k} = {v} - xi{k}")

    figure(3, 7, obs_errors, lambda i: f"e{i + 1} [{vel[i][1]}]", "fig4_observation_errors.png", "upper right")

    def surfaces(ax: Axes, i: int) -> None:
        if f"controller.s{i + 1}" in c:
            ax.plot(t, c[f"controller.s{i + 1}"], label=f"s{i + 1}")

    figure(3, 7, surfaces, lambda i: f"s{i + 1}", "fig5_sliding_surfaces.png", "upper right")
    return paths
