"""Campaign plots: isolation confusion matrix, delay histograms, deviation against fault size; for a
campaign of families also the per-family rates and the per-family delays and deviations."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .stats import LABELS

__all__ = ["plot_campaign", "plot_family_rates", "plot_family_faults"]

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


def plot_deviation(rows: Sequence[dict[str, Any]], path: Path, key: str = "max_pos_dev") -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for kind in ("stuck", "dead", "incipient", "none"):
        rs = [r for r in rows if r["fault_kind"] == kind and r.get(key) is not None and r.get("fault_size") is not None]
        if not rs:
            continue
        colour, marker = _KIND_STYLE[kind]
        good = [r for r in rs if r.get("correct_isolation")]
        bad = [r for r in rs if not r.get("correct_isolation")]
        if good:
            ax.scatter([r["fault_size"] for r in good], [max(r[key], 1e-6) for r in good], s=18,
                       color=colour, marker=marker, label=f"{kind}" + (" (isolated correctly)" if kind != "none" else " (no fault)"))
        if bad:
            ax.scatter([r["fault_size"] for r in bad], [max(r[key], 1e-6) for r in bad], s=40,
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


def plot_family_rates(fams: dict[str, dict[str, Any]], path: Path) -> Path:
    """Per family: false alarms, detected and isolated-correctly shares of the faults >= 1000 N,
    loss of control (bars), with the run counts."""
    plt = _figure()
    names = [n for n in fams if n != "all"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0))
    x = np.arange(len(names))
    w = 0.38
    det = [100 * (fams[n]["detected"] or 0) for n in names]
    iso = [100 * (fams[n]["isolated_correctly"] or 0) for n in names]
    axes[0].bar(x - w / 2, det, w, label="detected", color="tab:blue")
    axes[0].bar(x + w / 2, iso, w, label="isolated correctly", color="tab:green")
    for i, n in enumerate(names):
        axes[0].text(i, 2, f"n={fams[n]['significant_faults']}", ha="center", fontsize=7, color="white")
    axes[0].set_ylim(0, 105)
    axes[0].set_ylabel("% of faults >= 1000 N")
    axes[0].set_title("Detection and isolation per family")
    axes[0].legend(fontsize=8, loc="lower right")
    keys = (("false_alarms", "false alarms (fault-free)", "tab:red"),
            ("alarms_before_fault", "alarms before the fault", "tab:orange"),
            ("loss_of_control", "loss of control", "k"))
    w3 = 0.27
    for k, (key, label, colour) in enumerate(keys):
        axes[1].bar(x + (k - 1) * w3, [fams[n][key] for n in names], w3, label=label, color=colour)
    axes[1].set_ylabel("runs")
    axes[1].set_title("False alarms and loss of control per family")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_family_faults(rows: Sequence[dict[str, Any]], fams: dict[str, dict[str, Any]], path: Path) -> Path:
    """Per family: detection delays of the abrupt faults >= 1000 N (box), and the post-fault
    position deviation against the fault time (whole run: also during moves)."""
    plt = _figure()
    names = [n for n in fams if n != "all"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0))
    data = [[r["detection_delay"] for r in rows if r.get("family") == n and r.get("significant")
             and r.get("abrupt") and r.get("detection_delay") is not None] for n in names]
    if any(data):
        axes[0].boxplot([d if d else [np.nan] for d in data], whis=(0, 90))
        axes[0].set_xticks(range(1, len(names) + 1), names, rotation=20, ha="right", fontsize=8)
        axes[0].set_yscale("log")
    else:
        axes[0].text(0.5, 0.5, "no detections", ha="center", va="center", transform=axes[0].transAxes)
    axes[0].set_ylabel("detection delay [s] (whiskers: min, p90)")
    axes[0].set_title("Abrupt faults >= 1000 N")
    cmap = plt.get_cmap("tab10")
    for i, n in enumerate(names):
        rs = [r for r in rows if r.get("family") == n and r.get("significant")
              and r.get("post_fault_pos_dev") is not None]
        if rs:
            axes[1].scatter([r["fault_time"] for r in rs], [max(r["post_fault_pos_dev"], 1e-6) for r in rs],
                            s=14, color=cmap(i % 10), label=n)
    axes[1].set_yscale("log")
    axes[1].set_xlabel("fault time [s]")
    axes[1].set_ylabel("max position error after the fault [m]")
    axes[1].set_title("Post-fault deviation (vs the reference)")
    axes[1].grid(True, which="both", alpha=0.3)
    if axes[1].get_legend_handles_labels()[0]:
        axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_campaign(rows: Sequence[dict[str, Any]], summary: dict[str, Any], out: Path) -> list[Path]:
    """Writes confusion.png, delays.png and deviation.png into ``out`` (and for a campaign of
    families family_rates.png and family_faults.png); returns their paths."""
    ok = [r for r in rows if r.get("status") == "ok"]
    fams = summary.get("families")
    paths = [plot_confusion(summary, out / "confusion.png"), plot_delays(ok, out / "delays.png"),
             plot_deviation(ok, out / "deviation.png", "post_fault_pos_dev" if fams else "max_pos_dev")]
    if fams:
        paths += [plot_family_rates(fams, out / "family_rates.png"),
                  plot_family_faults(ok, fams, out / "family_faults.png")]
    return paths
