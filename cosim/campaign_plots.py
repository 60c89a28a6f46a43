"""Campaign plots: isolation confusion matrix, delay histograms, deviation against fault size."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .campaign_stats import LABELS

__all__ = ["plot_campaign"]

_KIND_STYLE = {"stuck": ("tab:red", "o"), "dead": ("tab:gray", "s"), "incipient": ("tab:blue", "^"),
               "none": ("tab:green", "x")}


def _figure() -> Any:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_confusion(summary: dict[str, Any], path: Path) -> Path:
    plt = _figure()
    m = np.asarray(summary["confusion_matrix"]["rows_true_cols_isolated"], dtype=float)
    row_sum = m.sum(axis=1, keepdims=True)
    frac = np.divide(m, row_sum, out=np.zeros_like(m), where=row_sum > 0)
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    im = ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            if m[i, j]:
                ax.text(j, i, f"{int(m[i, j])}", ha="center", va="center",
                        color="white" if frac[i, j] > 0.6 else "black")
    ax.set_xticks(range(len(LABELS)), [f"T{x}" if x != "none" else x for x in LABELS])
    ax.set_yticks(range(len(LABELS)), [f"T{x}" if x != "none" else x for x in LABELS])
    ax.set_xlabel("isolated thruster")
    ax.set_ylabel("true faulty thruster")
    ax.set_title("Isolation confusion matrix (counts; colour = row fraction)")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_delays(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    plt = _figure()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, title in ((axes[0], "detection_delay", "detection delay"),
                           (axes[1], "isolation_delay", "isolation delay")):
        kinds = sorted({r["fault_kind"] for r in rows if r.get(key) is not None})
        data = [[r[key] for r in rows if r.get(key) is not None and r["fault_kind"] == k] for k in kinds]
        allv = [v for d in data for v in d]
        if allv:
            # Delays span milliseconds (abrupt faults) to tens of seconds (slow incipient ones):
            # logarithmic bins; a delay below the first edge is counted in the first bin.
            lo = max(min(v for v in allv if v > 0) if any(v > 0 for v in allv) else 1e-3, 1e-4)
            hi = max(max(allv), lo * 10)
            bins = np.logspace(np.log10(lo) - 0.05, np.log10(hi) + 0.05, 31)
            data = [np.clip(d, bins[0], None) for d in data]
            ax.hist(data, bins=bins, stacked=True, label=kinds,
                    color=[_KIND_STYLE.get(k, ("k", "o"))[0] for k in kinds])
            ax.set_xscale("log")
            med = float(np.median(allv))
            ax.axvline(med, color="k", ls="--", lw=1, label=f"median {med:.2f} s")
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no events", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(f"{title} after the fault [s] (log scale)")
        ax.set_ylabel("runs")
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_deviation(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for kind in ("stuck", "dead", "incipient", "none"):
        rs = [r for r in rows if r["fault_kind"] == kind and r.get("max_pos_dev") is not None]
        if not rs:
            continue
        colour, marker = _KIND_STYLE[kind]
        good = [r for r in rs if r.get("correct_isolation")]
        bad = [r for r in rs if not r.get("correct_isolation")]
        if good:
            ax.scatter([r["fault_size"] for r in good], [r["max_pos_dev"] for r in good], s=18,
                       color=colour, marker=marker, label=f"{kind}" + (" (isolated correctly)" if kind != "none" else " (no fault)"))
        if bad:
            ax.scatter([r["fault_size"] for r in bad], [r["max_pos_dev"] for r in bad], s=40,
                       facecolors="none", edgecolors=colour, marker=marker,
                       label=f"{kind} (" + ("false alarm" if kind == "none" else "missed / wrong") + ")")
    ax.set_xlabel("fault size |T-bar - T_j(t_f-)| [N]")
    ax.set_ylabel("max position deviation after the fault [m]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Deviation against fault size")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_campaign(rows: Sequence[dict[str, Any]], summary: dict[str, Any], out: Path) -> list[Path]:
    """Writes confusion.png, delays.png and deviation.png into ``out``; returns their paths."""
    ok = [r for r in rows if r.get("status") == "ok"]
    return [plot_confusion(summary, out / "confusion.png"), plot_delays(ok, out / "delays.png"),
            plot_deviation(ok, out / "deviation.png")]
