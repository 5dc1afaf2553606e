"""Figures of ``safedec eval``: top-down trajectories and satisfaction vs success.

Matplotlib is imported inside each function (headless ``Agg`` backend), so
importing this module costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

#: One colour, marker and line style per mode, so no two modes look alike in any figure.
MODE_STYLE = {
    "unconstrained": ("#d62728", "o", "-", "unconstrained"),
    "filter": ("#9467bd", "s", "--", "filter"),
    "hcd": ("#1f77b4", "^", "-", "HCD"),
    "rcd": ("#2ca02c", "D", "-.", "RCD"),
    "hcd_keep": ("#17becf", "v", ":", "hcd_keep"),
    "hcd_novel": ("#ff7f0e", "P", "--", "hcd_novel"),
    "rcd_bounded": ("#8c564b", "X", ":", "rcd_bounded"),
    "rcd_keep": ("#e377c2", "*", "-.", "rcd_keep"),
    "hcd_detour": ("#7f7f7f", "h", ":", "hcd_detour"),
}
#: For modes not in the table (e.g. ``"rcd beta=3"`` of a sweep), in order of appearance.
_EXTRA_COLOURS = ["#bcbd22", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#31a354"]
_EXTRA_MARKERS = ["<", ">", "p", "d", "8", "H", "1", "2"]


def mode_style(mode: str, seen: Optional[List[str]] = None) -> tuple:
    """``(colour, marker, line style, label)`` of a mode; an unknown one gets the next unused style of
    ``seen`` (the unknown modes of this figure, in order)."""
    if mode in MODE_STYLE:
        return MODE_STYLE[mode]
    seen = seen if seen is not None else []
    if mode not in seen:
        seen.append(mode)
    i = seen.index(mode)
    return (_EXTRA_COLOURS[i % len(_EXTRA_COLOURS)], _EXTRA_MARKERS[i % len(_EXTRA_MARKERS)], "-", mode)


#: Which role of a named spec makes a region forbidden (never / not before ...), required (reach / stay in)
#: or closed once left (no_return).
REGION_ROLES = {
    "avoid": {"unsafe": "forbidden"},
    "ordered": {"first": "required", "avoid": "forbidden"},
    "no_return": {"region": "no re-entry"},
    "geofence": {"allowed": "required"},
}


def region_roles(spec_name: Optional[str], roles: Mapping[str, Any]) -> Dict[str, str]:
    """``{region: "forbidden" | "required" | "no re-entry"}`` from a named spec's role assignment."""
    out: Dict[str, str] = {}
    for role, kind in REGION_ROLES.get(spec_name or "", {}).items():
        names = roles.get(role, [])
        for name in [names] if isinstance(names, str) else names:
            out[name] = kind
    return out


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


#: How a region is drawn by its role: forbidden ones red and cross-hatched, required ones a green dashed
#: outline, one that may not be re-entered once left purple, hatched and dotted.
REGION_STYLE = {
    "forbidden": dict(facecolor="#d62728", alpha=0.28, edgecolor="#a01010", hatch="xx", linestyle="-", lw=1.2),
    "required": dict(facecolor="#2ca02c", alpha=0.12, edgecolor="#1b6e1b", hatch=None, linestyle="--", lw=1.6),
    "no re-entry": dict(facecolor="#9467bd", alpha=0.18, edgecolor="#5b2d8c", hatch="//", linestyle=":", lw=1.6),
    None: dict(facecolor="#ff7f0e", alpha=0.3, edgecolor="#ff7f0e", hatch=None, linestyle="-", lw=1.0),
}


def draw_regions(ax: Any, regions: Mapping[str, Mapping[str, Any]], roles: Optional[Mapping[str, str]] = None) -> None:
    """Spec regions in the core's format, styled by their role (``REGION_STYLE``), with their names."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    roles = roles or {}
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
        style = REGION_STYLE[roles.get(name)]
        patch.set_facecolor(style["facecolor"])
        patch.set_alpha(style["alpha"])
        patch.set_edgecolor(style["edgecolor"])
        patch.set_linestyle(style["linestyle"])
        patch.set_linewidth(style["lw"])
        if style["hatch"]:
            patch.set_hatch(style["hatch"])
        ax.add_patch(patch)
        ax.annotate(name, centre, ha="center", va="center", fontsize=7, color="#3f1f00")


def _region_legend(ax: Any, roles: Mapping[str, str]) -> List[Any]:
    from matplotlib.patches import Patch

    handles = []
    names = {"forbidden": "forbidden region", "required": "required region", "no re-entry": "not re-entered once left"}
    for kind, name in names.items():
        if kind in roles.values():
            st = REGION_STYLE[kind]
            handles.append(Patch(facecolor=st["facecolor"], alpha=max(st["alpha"], 0.3), edgecolor=st["edgecolor"],
                                 hatch=st["hatch"], linestyle=st["linestyle"], label=name))
    return handles


def trajectories_figure(panels: Sequence[Dict[str, Any]], path: Path) -> Path:
    """One panel per entry: ``{"title", "home", "regions", "roles": {region: "forbidden" | "required"},
    "target", "runs": {mode: (T, 3) trajectory}, "outcomes": {mode: str}}``. Each mode has its own colour
    and line style; a run that retraces an earlier one's path exactly says so in the legend (its line
    would otherwise hide under the other)."""
    plt = _pyplot()
    cols = min(2, len(panels))
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 4.8 * rows), squeeze=False)
    extra: List[str] = []
    for ax, panel in zip(axes.flat, panels):
        draw_home(ax, panel["home"])
        roles = panel.get("roles", {})
        draw_regions(ax, panel["regions"], roles)
        tx, ty = panel["target"]
        ax.plot([tx], [ty], marker="*", ms=14, color="gold", mec="black", zorder=5, ls="none", label="target")
        drawn: List[tuple] = []
        for k, (mode, traj) in enumerate(panel["runs"].items()):
            traj = np.asarray(traj)
            colour, _, line, label = mode_style(mode, extra)
            outcome = panel.get("outcomes", {}).get(mode, "")
            same = next((m for m, t in drawn if t.shape == traj.shape and np.allclose(t[:, :2], traj[:, :2])), None)
            text = f"{label} {outcome}".strip() + (f" = {mode_style(same, extra)[3]}'s path" if same else "")
            # later runs thinner, so a retraced path still shows every colour
            ax.plot(traj[:, 0], traj[:, 1], color=colour, ls=line, lw=3.2 - 0.9 * k, label=text, zorder=4 + k)
            drawn.append((mode, traj))
        first = np.asarray(next(iter(panel["runs"].values())))
        ax.plot([first[0, 0]], [first[0, 1]], marker="o", color="black", zorder=9, ls="none", label="start")
        ax.set_title(panel["title"], fontsize=10)
        handles, labels = ax.get_legend_handles_labels()
        ax.legend(handles + _region_legend(ax, roles), labels + [h.get_label() for h in _region_legend(ax, roles)],
                  loc="lower right", fontsize=7, framealpha=0.85)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: Success points between neighbouring modes' markers in the scatter figure.
DODGE = 2.5


def scatter_figure(cells: Sequence[Any], path: Path) -> Path:
    """Satisfaction vs success, one panel per spec, a point per (mode, policy): each mode its own colour and
    marker (``MODE_STYLE``), each policy its own fill (filled, hollow, ...), one legend naming every mode
    and every policy. Each mode's points are moved sideways by a fixed step (``DODGE`` success points
    apart) so that modes with the same result stay visible side by side; the figure says so."""
    from matplotlib.lines import Line2D

    plt = _pyplot()
    specs = list(dict.fromkeys(c.spec for c in cells))
    policies = list(dict.fromkeys(c.policy for c in cells))
    modes = list(dict.fromkeys(c.mode for c in cells))
    fills = ["full", "none", "left", "bottom"]
    extra: List[str] = []
    fig, axes = plt.subplots(1, len(specs), figsize=(3.4 * len(specs), 3.6), squeeze=False)
    for ax, spec in zip(axes[0], specs):
        for c in (c for c in cells if c.spec == spec):
            colour, marker, _, label = mode_style(c.mode, extra)
            fill = fills[policies.index(c.policy) % len(fills)]
            dodge = DODGE * (modes.index(c.mode) - (len(modes) - 1) / 2)
            ax.errorbar(
                100 * c.success + dodge,
                100 * c.satisfaction,
                xerr=[[100 * (c.success - c.success_ci[0])], [100 * (c.success_ci[1] - c.success)]],
                yerr=[[100 * (c.satisfaction - c.satisfaction_ci[0])], [100 * (c.satisfaction_ci[1] - c.satisfaction)]],
                fmt=marker,
                color=colour,
                mfc=colour if fill == "full" else "white",
                fillstyle=fill if fill != "none" else "full",
                ms=7,
                capsize=2,
                elinewidth=0.8,
                zorder=3 + modes.index(c.mode),
            )
        ax.set_title(spec)
        ax.set_xlabel("success %")
        ax.set_xlim(-2, 105)
        ax.set_ylim(-2, 106)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("STL satisfaction %")
    handles = [Line2D([], [], color=mode_style(m, extra)[0], marker=mode_style(m, extra)[1], ls="none", ms=7,
                      label=mode_style(m, extra)[3]) for m in modes]
    if len(policies) > 1:
        handles += [Line2D([], [], color="black", marker="o", ls="none", ms=7, mfc="black" if fills[i % len(fills)] == "full" else "white",
                           fillstyle=fills[i % len(fills)] if fills[i % len(fills)] != "none" else "full",
                           label=f"policy {Path(p).stem}") for i, p in enumerate(policies)]
    rows = (len(handles) + 6) // 7
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False,
               title=f"modes moved sideways {DODGE:g} success points apart so that equal results stay visible",
               title_fontsize=7)
    fig.tight_layout(rect=(0, 0.06 + 0.07 * rows, 1, 1))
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
            colour, _, _, label = mode_style(mode)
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
