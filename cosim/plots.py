"""The paper's Figs 2-5 and the mission path as PNG files (matplotlib, Agg backend: no display needed)."""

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
    "fig6_path.png": "Mission path: x-y of the vehicle, the waypoints and the fault",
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
        if f"controller.{var}_ref" in c:    # a mission: the set point changes (row n: over step n-1 -> n)
            r = np.array(c[f"controller.{var}_ref"], dtype=float)
            ax.step(t, r * scale, where="pre", color="k", lw=0.8, ls="--", label=f"{var}_ref")
        else:
            ax.axhline(ref * scale, color="k", lw=0.8, ls="--", label=f"{var}_ref")
        if f"controller.{var}_d" in c:      # the controller's own reference trajectory
            ax.plot(t, c[f"controller.{var}_d"] * scale, color="tab:green", lw=0.8, label=f"{var}_d")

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
    if "plant.x" in c and "plant.y" in c and len(t):
        save(path_figure(plt, t, c, set_point, t_fault, t_detect), "fig6_path.png")
    return paths


def waypoints_of(columns: Mapping[str, np.ndarray],
                 set_point: tuple[float, float, float]) -> list[tuple[float, float, float]]:
    """The successive set points of a run: from the recorded controller x_ref, y_ref, phi_ref if
    there (a mission), else the one set point."""
    if not all(f"controller.{v}_ref" in columns for v in ("x", "y", "phi")):
        return [set_point]
    pts = np.column_stack([np.asarray(columns[f"controller.{v}_ref"], dtype=float) for v in ("x", "y", "phi")])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return [set_point]
    change = np.r_[True, np.any(pts[1:] != pts[:-1], axis=1)]
    return [tuple(float(v) for v in p) for p in pts[change]]  # type: ignore[misc]


def path_figure(plt: object, t: np.ndarray, c: Mapping[str, np.ndarray], set_point: tuple[float, float, float],
                t_fault: float | None, t_detect: float | None) -> Figure:
    """x-y plot: the true path, the measured positions if recorded, the waypoints in order with
    their heading, the start, the fault and the detection points."""
    fig, ax = plt.subplots(figsize=(7, 7))  # type: ignore[attr-defined]
    x, y = np.asarray(c["plant.x"], dtype=float), np.asarray(c["plant.y"], dtype=float)
    if "plant.x_meas" in c and "plant.y_meas" in c:
        ax.plot(c["plant.x_meas"], c["plant.y_meas"], ",", color="0.6", alpha=0.5, label="measured")
    ax.plot(x, y, color="tab:blue", lw=1.0, label="path (true)")
    ax.plot(x[:1], y[:1], "o", color="tab:blue", ms=6, label="start")
    wps = waypoints_of(c, set_point)
    for k, (wx, wy, wphi) in enumerate(wps):
        ax.plot(wx, wy, "s", mfc="none", mec="k", ms=9, label="waypoints" if k == 0 else None)
        ax.annotate(str(k + 1), (wx, wy), textcoords="offset points", xytext=(6, 6), fontsize=8)
        L = 0.15
        ax.annotate("", (wx + L * math.cos(wphi), wy + L * math.sin(wphi)), (wx, wy),
                    arrowprops={"arrowstyle": "->", "color": "k", "lw": 0.8})
    if len(wps) > 1:
        ax.plot([w[0] for w in wps], [w[1] for w in wps], ":", color="k", lw=0.6)
    for when, style, label in ((t_fault, ("X", "tab:red"), "fault"), (t_detect, ("D", "tab:purple"), "detected")):
        if when is not None and len(t) and t[0] <= when <= t[-1]:
            k = min(len(t) - 1, int(np.searchsorted(t, when)))
            ax.plot(x[k], y[k], style[0], color=style[1], ms=10, label=f"{label} ({t[k]:.2f} s)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig
