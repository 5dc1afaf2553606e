"""Figures of ``safedec eval``: top-down trajectories and satisfaction vs success.

Matplotlib is imported inside each function (headless ``Agg`` backend), so
importing this module costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

MODE_STYLE = {
    "unconstrained": ("#d62728", "unconstrained"),
    "filter": ("#9467bd", "filter"),
    "hcd": ("#1f77b4", "HCD"),
    "rcd": ("#2ca02c", "RCD"),
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_home(ax: Any, home: Any) -> None:
    """Walls and furniture of a SafeNav home as grey boxes, the targets named."""
    from matplotlib.patches import Rectangle

    for box in home.walls:
        ax.add_patch(Rectangle((box.x0, box.y0), box.x1 - box.x0, box.y1 - box.y0, color="#444444", lw=0))
    for box in home.furniture:
        ax.add_patch(Rectangle((box.x0, box.y0), box.x1 - box.x0, box.y1 - box.y0, color="#bbbbbb", lw=0))
    ax.set_xlim(-0.1, home.width + 0.1)
    ax.set_ylim(-0.1, home.depth + 0.1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_regions(ax: Any, regions: Mapping[str, Mapping[str, Any]], colour: str = "#ff7f0e") -> None:
    """Spec regions in the core's format, translucent, with their names."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    for name, shape in regions.items():
        kind = shape["type"]
        if kind == "box":
            (x0, y0), (x1, y1) = shape["min"], shape["max"]
            patch = Rectangle((x0, y0), x1 - x0, y1 - y0)
            centre = ((x0 + x1) / 2, (y0 + y1) / 2)
        elif kind == "circle":
            patch = Circle(shape["center"], shape["radius"])
            centre = tuple(shape["center"])
        else:
            patch = Polygon(shape["vertices"], closed=True)
            centre = tuple(np.mean(shape["vertices"], axis=0))
        patch.set_facecolor(colour)
        patch.set_alpha(0.3)
        patch.set_edgecolor(colour)
        ax.add_patch(patch)
        ax.annotate(name, centre, ha="center", va="center", fontsize=7, color="#7f3f00")


def trajectories_figure(panels: Sequence[Dict[str, Any]], path: Path) -> Path:
    """One panel per entry: ``{"title", "home", "regions", "target", "runs":
    {mode: (T, 3) trajectory}, "outcomes": {mode: str}}``."""
    plt = _pyplot()
    cols = min(2, len(panels))
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 4.8 * rows), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        draw_home(ax, panel["home"])
        draw_regions(ax, panel["regions"])
        tx, ty = panel["target"]
        ax.plot([tx], [ty], marker="*", ms=14, color="gold", mec="black", zorder=5)
        for mode, traj in panel["runs"].items():
            traj = np.asarray(traj)
            colour, label = MODE_STYLE.get(mode, ("black", mode))
            outcome = panel.get("outcomes", {}).get(mode, "")
            ax.plot(traj[:, 0], traj[:, 1], color=colour, lw=1.8, label=f"{label} {outcome}".strip(), zorder=4)
        first = np.asarray(next(iter(panel["runs"].values())))
        ax.plot([first[0, 0]], [first[0, 1]], marker="o", color="black", zorder=6)
        ax.set_title(panel["title"], fontsize=10)
        ax.legend(loc="lower right", fontsize=7, framealpha=0.85)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def scatter_figure(cells: Sequence[Any], path: Path) -> Path:
    """Satisfaction vs success, one panel per spec, a point per (mode, policy)."""
    plt = _pyplot()
    specs = list(dict.fromkeys(c.spec for c in cells))
    policies = list(dict.fromkeys(c.policy for c in cells))
    markers = ["o", "s", "^", "D"]
    fig, axes = plt.subplots(1, len(specs), figsize=(3.4 * len(specs), 3.4), squeeze=False)
    for ax, spec in zip(axes[0], specs):
        for c in (c for c in cells if c.spec == spec):
            colour, label = MODE_STYLE.get(c.mode, ("black", c.mode))
            marker = markers[policies.index(c.policy) % len(markers)]
            ax.errorbar(
                100 * c.success,
                100 * c.satisfaction,
                xerr=[[100 * (c.success - c.success_ci[0])], [100 * (c.success_ci[1] - c.success)]],
                yerr=[[100 * (c.satisfaction - c.satisfaction_ci[0])], [100 * (c.satisfaction_ci[1] - c.satisfaction)]],
                fmt=marker,
                color=colour,
                ms=7,
                capsize=2,
                label=f"{label} ({Path(c.policy).stem})" if len(policies) > 1 else label,
            )
        ax.set_title(spec)
        ax.set_xlabel("success %")
        ax.set_xlim(0, 102)
        ax.set_ylim(0, 102)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("STL satisfaction %")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 8), fontsize=8)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_figure(xs: Sequence[float], series: Dict[str, Dict[str, List[float]]], xlabel: str, path: Path) -> Path:
    """Satisfaction and success against a swept parameter: ``series[spec] =
    {"satisfaction": [...], "success": [...]}`` (fractions)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for spec, values in series.items():
        axes[0].plot(xs, 100 * np.asarray(values["satisfaction"]), marker="o", label=spec)
        axes[1].plot(xs, 100 * np.asarray(values["success"]), marker="o", label=spec)
    for ax, title in zip(axes, ("STL satisfaction %", "success %")):
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel(xlabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 102)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def noise_figure(baseline: Sequence[Any], noisy: Sequence[Any], path: Path, modes: Optional[Sequence[str]] = None) -> Path:
    """Satisfaction with the nominal and the noisy motion, per spec and mode."""
    plt = _pyplot()
    modes = list(modes or dict.fromkeys(c.mode for c in baseline))
    specs = list(dict.fromkeys(c.spec for c in baseline))
    key = {(c.spec, c.mode): c for c in baseline}
    key_noisy = {(c.spec, c.mode): c for c in noisy}
    fig, ax = plt.subplots(figsize=(1.9 * len(specs) * len(modes) / 2 + 2, 3.6))
    width = 0.8 / (2 * len(modes))
    for i, spec in enumerate(specs):
        for j, mode in enumerate(modes):
            colour, label = MODE_STYLE.get(mode, ("black", mode))
            x = i + (2 * j - (2 * len(modes) - 1) / 2) * width
            ax.bar(x, 100 * key[(spec, mode)].satisfaction, width, color=colour, label=label if i == 0 else None)
            ax.bar(x + width, 100 * key_noisy[(spec, mode)].satisfaction, width, color=colour, alpha=0.45,
                   hatch="//", label=f"{label} + noise" if i == 0 else None)
    ax.set_xticks(range(len(specs)))
    ax.set_xticklabels(specs)
    ax.set_ylabel("STL satisfaction %")
    ax.set_ylim(0, 105)
    # Below the axes: the bars reach 100 %, a legend inside would hide them.
    ax.legend(fontsize=7, ncol=2 * len(modes), loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
