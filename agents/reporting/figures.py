"""The report's matplotlib figures, each from plain numbers (no run files read here).

* :func:`uniqueness_vs_return` - paper Fig. 3: relative uniqueness against return, a point per member;
* :func:`return_boxes` - paper Fig. 5: the members' returns per method, a box each;
* :func:`learning_curves` - training return (rolling mean) with the early-termination ratio;
* :func:`uniqueness_heatmap` - ``D^rho`` between every pair of members of a task;
* :func:`behaviour_map` - every member of every method in gait-descriptor space;
* :func:`sweep_cells_figure` - a sweep's cells: return against relative state diversity, with intervals;
* :func:`population_overview` - ``ipd-plot``'s figure of a few runs: each member at (uniqueness,
  return) and its learning curve, a colour per member.

Every figure is one PNG written atomically, drawn with the Agg backend (no display needed), at
a resolution that keeps it small (about 100 KB).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ipd_zoo.fileio.atomic import atomic_write_bytes  # noqa: E402

from ..methods.roles import method_colour, role  # noqa: E402

__all__ = [
    "DPI",
    "MemberCurve",
    "RunPoints",
    "population_overview",
    "method_color",
    "uniqueness_vs_return",
    "return_boxes",
    "learning_curves",
    "uniqueness_heatmap",
    "behaviour_map",
    "PRINT_DPI",
    "save_figure",
    "sweep_cells_figure",
    "compact_png",
]

#: Pixels per inch of every figure (a panel of 5 x 4 inches is 400 x 320 pixels).
DPI = 80
#: Pixels per inch of the figures meant for print (Fig. 3): 7 x 5.5 inches is 1050 x 825 pixels.
PRINT_DPI = 150


def method_color(method: str) -> str:
    """The method's colour, the same in every figure: by its role (:func:`agents.methods.roles.method_colour`).

    :param method: the method's name.
    """
    return method_colour(method)


def compact_png(data: bytes) -> bytes:
    """The PNG re-encoded with a 256-colour palette when that is smaller (plots and renders
    lose nothing visible; files shrink three- to five-fold).

    :param data: a PNG file's bytes.
    """
    from PIL import Image

    with Image.open(io.BytesIO(data)) as image:
        paletted = image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        buffer = io.BytesIO()
        paletted.save(buffer, format="PNG", optimize=True)
    smaller = buffer.getvalue()
    return smaller if len(smaller) < len(data) else data


def save_figure(fig: plt.Figure, path: Path | str, dpi: int = DPI, close: bool = True) -> Path:
    """Save ``fig`` as PNG at ``path`` (atomically) and close it.

    :param fig: the figure.
    :param path: the file to write; its folder is created.
    :param dpi: pixels per inch.
    :param close: close the figure (a command line's only figure may stay open, for its caller to inspect).
    :returns: the path written.
    """
    path = Path(path)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    if close:
        plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, compact_png(buffer.getvalue()))
    return path


def _panels(count: int, width: float = 5.0, height: float = 4.0, max_cols: int = 3) -> tuple[plt.Figure, list]:
    cols = min(count, max_cols)
    rows = math.ceil(count / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    flat = list(axes.flat)
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat[:count]


def uniqueness_vs_return(
    points: Mapping[str, Mapping[str, tuple[Sequence[float | None], Sequence[float | None]]]],
    path: Path | str,
    *,
    notes: Mapping[str, str] | None = None,
    intervals: Mapping[str, Mapping[str, tuple[tuple[float, float, float], tuple[float, float, float]]]] | None = None,
) -> Path:
    """Paper Fig. 3: a point per member at (relative uniqueness, evaluation return), a panel per task,
    sized for print (7 x 5.5 inches a panel at :data:`PRINT_DPI`).

    PPO's own spread is shaded: the range of its members' relative uniqueness (a vertical band)
    and of their returns (a horizontal band), so a method's points can be read against it.

    :param points: ``{task: {method: (relative uniquenesses, returns)}}``, one entry per member.
    :param path: the PNG to write.
    :param notes: ``{task: text}`` written in a panel that has no points (e.g. no PPO baseline).
    :param intervals: ``{task: {method: ((x, x_low, x_high), (y, y_low, y_high))}}``: each
        population's mean with its 95 % intervals, drawn as a cross.
    """
    notes, intervals = notes or {}, intervals or {}
    with plt.rc_context({"font.size": 12}):
        fig, axes = _panels(len(points), width=7.0, height=5.5, max_cols=2)
        for ax, (task, by_method) in zip(axes, points.items()):
            _fig3_panel(ax, task, by_method, notes.get(task), intervals.get(task, {}))
        fig.suptitle("Each point is one member; right of the dashed line: more distinct than independent PPO "
                     "seeds; grey bands: PPO's own spread", fontsize=12, wrap=True)
        fig.tight_layout()
    return save_figure(fig, path, dpi=PRINT_DPI)


def _fig3_panel(ax, task: str, by_method, note: str | None, intervals) -> None:
    drawn = False
    for method, (xs, ys) in by_method.items():
        pairs = [(x, y) for x, y in zip(xs, ys) if x is not None and y is not None]
        if not pairs:
            continue
        x, y = zip(*pairs)
        if role(method) == "baseline" and len(pairs) > 1:
            ax.axvspan(min(x), max(x), color=method_color(method), alpha=0.15, lw=0, label="PPO members' range")
            ax.axhspan(min(y), max(y), color=method_color(method), alpha=0.10, lw=0)
        ax.scatter(x, y, s=60, color=method_color(method), edgecolors="black", linewidths=0.6,
                   label=method.upper(), zorder=3)
        drawn = True
    for method, ((x, x0, x1), (y, y0, y1)) in intervals.items():
        ax.errorbar([x], [y], xerr=[[x - x0], [x1 - x]], yerr=[[y - y0], [y1 - y]], fmt="s", ms=9,
                    color=method_color(method), mec="black", capsize=4, lw=1.5, zorder=4)
    if not drawn:
        ax.text(0.5, 0.5, note or "no members to show", transform=ax.transAxes, ha="center", va="center", wrap=True)
        ax.set_xticks([])
        ax.set_yticks([])
    else:
        ax.axvline(1.0, color="black", ls="--", lw=1, label="PPO level (x = 1)")
        if intervals:
            ax.plot([], [], "s", color="black", label="population mean, 95 % interval")
        ax.legend(fontsize=10, loc="best")
    ax.set_xlabel("relative uniqueness (mean D^ρ to own population / PPO's)")
    ax.set_ylabel("evaluation return (mean over episodes)")
    ax.set_title(f"{task}: uniqueness vs return")
    ax.grid(alpha=0.3)


def return_boxes(returns: Mapping[str, Mapping[str, Sequence[float | None]]], path: Path | str) -> Path:
    """Paper Fig. 5: a box of the members' evaluation returns per method, a panel per task.

    :param returns: ``{task: {method: member returns}}`` (``None`` entries are left out).
    :param path: the PNG to write.
    """
    fig, axes = _panels(len(returns))
    for ax, (task, by_method) in zip(axes, returns.items()):
        kept = {m: [v for v in values if v is not None and math.isfinite(v)] for m, values in by_method.items()}
        methods = [m for m, values in kept.items() if values]
        data = [np.asarray(kept[m], dtype=float) for m in methods]
        if data:
            boxes = ax.boxplot(data, patch_artist=True, widths=0.6, showmeans=True,
                               meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "black"})
            ax.set_xticks(range(1, len(methods) + 1), [m.upper() for m in methods])
            for patch, method in zip(boxes["boxes"], methods):
                patch.set_facecolor(method_color(method))
                patch.set_alpha(0.6)
            for i, values in enumerate(data, start=1):  # the members themselves, jittered
                jitter = np.linspace(-0.12, 0.12, len(values)) if len(values) > 1 else np.zeros(1)
                ax.scatter(i + jitter, values, s=12, color="black", zorder=3)
        ax.set_xlabel("method")
        ax.set_ylabel("evaluation return (mean over episodes)")
        ax.set_title(f"{task}: members' returns")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Box: quartiles of the members' returns; line: median; diamond: mean; dots: members",
                 fontsize=10, wrap=True)
    fig.tight_layout()
    return save_figure(fig, path)


@dataclass
class MemberCurve:
    """One member's training curve."""

    label: str
    steps: np.ndarray  #: environment steps at the end of each iteration
    returns: np.ndarray  #: training return, already smoothed (NaN before the first episode)
    early_ratio: np.ndarray  #: fraction of episodes the constraint ended, smoothed like the returns (NaN: none yet)


def _early_band(members: Sequence[MemberCurve]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per iteration (the members' common steps), the min, mean and max of their early ratios."""
    if not members:
        return (np.zeros(0),) * 4
    length = min(len(c.steps) for c in members)
    ratios = np.stack([np.asarray(c.early_ratio[:length], dtype=float) for c in members])
    finite_any = np.isfinite(ratios).any(axis=0)
    steps = np.asarray(members[0].steps[:length])[finite_any]
    ratios = ratios[:, finite_any]
    if not ratios.size:
        return (np.zeros(0),) * 4
    return steps, np.nanmin(ratios, axis=0), np.nanmean(ratios, axis=0), np.nanmax(ratios, axis=0)


def learning_curves(
    curves: Mapping[str, Sequence[MemberCurve]],
    path: Path | str,
    *,
    title: str,
    window: int,
) -> Path:
    """Training return of each member against steps, a panel per method; early ratio on a twin axis.

    :param curves: ``{panel title (e.g. the method): member curves}``.
    :param path: the PNG to write.
    :param title: the figure's title (e.g. the task).
    :param window: the rolling-mean window the returns were smoothed with (for the axis label).
    """
    fig, axes = _panels(len(curves), width=6.0, height=4.0, max_cols=2)
    cmap = plt.get_cmap("tab10")
    for ax, (name, members) in zip(axes, curves.items()):
        twin = ax.twinx()
        for i, curve in enumerate(members):
            ax.plot(curve.steps, curve.returns, color=cmap(i % 10), lw=1.2, label=curve.label)
        steps, low, mean, high = _early_band(members)
        if len(steps):
            # One band for the population: ten dotted lines per panel would hide the returns.
            twin.fill_between(steps, low, high, color="black", alpha=0.08, lw=0)
            twin.plot(steps, mean, color="black", lw=1.0, ls=":", label="early ratio (mean; band: range)")
            twin.legend(fontsize=7, loc="upper right")
        twin.set_ylim(-0.02, 1.02)
        twin.set_ylabel("early-termination ratio")
        ax.set_xlabel("environment steps per member")
        ax.set_ylabel(f"training return ({window}-iter. rolling mean)")
        ax.set_title(name)
        ax.grid(alpha=0.3)
        if members:
            ax.legend(fontsize=7, loc="upper left", ncol=2, framealpha=0.6)
    fig.suptitle(title, fontsize=11, wrap=True)
    fig.tight_layout()
    return save_figure(fig, path)


def uniqueness_heatmap(
    matrix: np.ndarray,
    labels: Sequence[str],
    groups: Sequence[tuple[str, int]],
    path: Path | str,
    *,
    title: str,
    metric: str,
    label: str | None = None,
) -> Path:
    """``D^rho`` between every pair of members, with a separator and a label per method group.

    :param matrix: ``(N, N)`` distances, rows and columns in the order of ``labels``.
    :param labels: one name per member.
    :param groups: ``(method, number of members)`` in order, summing to ``N``.
    :param path: the PNG to write.
    :param title: the figure's title.
    :param metric: the action distance, for the colour bar's label.
    :param label: the colour bar's label instead (e.g. for a state distance).
    """
    n = len(labels)
    if matrix.shape != (n, n) or sum(size for _, size in groups) != n:
        raise ValueError(f"a {matrix.shape} matrix for {n} labels in groups {list(groups)}")
    side = min(12.0, 3.5 + 0.3 * n)
    fig, ax = plt.subplots(figsize=(side + 1.5, side))
    image = ax.imshow(matrix, cmap="viridis", interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label=label or f"D^ρ: mean {metric} action distance")
    ticks = range(n)
    fontsize = 8 if n <= 30 else 6
    ax.set_xticks(ticks, labels, rotation=90, fontsize=fontsize)
    ax.set_yticks(ticks, labels, fontsize=fontsize)
    start = 0
    for method, size in groups:
        if start:
            ax.axhline(start - 0.5, color="white", lw=2)
            ax.axvline(start - 0.5, color="white", lw=2)
        ax.text(start + size / 2 - 0.5, -0.8, method.upper(), ha="center", va="bottom", fontsize=10,
                fontweight="bold", color=method_color(method))
        start += size
    ax.set_xlabel("member (method, index)")
    ax.set_ylabel("member (method, index)")
    ax.set_title(title, pad=22)
    fig.tight_layout()
    return save_figure(fig, path)


#: The descriptor pairs of a behaviour map's panels (``None``: the task's first foot contact).
BEHAVIOUR_AXES = (("forward_velocity", "torso_height"), (None, "stride_frequency"), ("torso_pitch", "torso_height"))
_AXIS_LABELS = {"forward_velocity": "forward velocity (m/s)", "torso_height": "torso height (m)",
                "torso_pitch": "torso pitch (rad)", "stride_frequency": "stride frequency (Hz)"}


def behaviour_map(
    descriptors: Mapping[str, Mapping[str, Sequence[Mapping[str, float]]]],
    path: Path | str,
) -> Path:
    """Every member of every method in gait-descriptor space: a row of panels per task
    (forward velocity / torso height, first foot's contact fraction / stride frequency,
    torso pitch / height), a point per member coloured by method.

    :param descriptors: ``{task: {method: one descriptor dict per member}}``.
    :param path: the PNG to write.
    """
    tasks = list(descriptors)
    with plt.rc_context({"font.size": 11}):
        fig, grid = plt.subplots(max(1, len(tasks)), len(BEHAVIOUR_AXES), figsize=(5.0 * len(BEHAVIOUR_AXES),
                                 4.2 * max(1, len(tasks))), squeeze=False)
        for axes, task in zip(grid, tasks):
            by_method = descriptors[task]
            names = [k for d in (d for ds in by_method.values() for d in ds) for k in d]
            contact = next((k for k in names if k.startswith("contact_")), "contact")
            for ax, (xk, yk) in zip(axes, BEHAVIOUR_AXES):
                xk = xk or contact
                for method, members in by_method.items():
                    pts = [(d.get(xk), d.get(yk)) for d in members]
                    pts = [(x, y) for x, y in pts if x is not None and y is not None
                           and math.isfinite(x) and math.isfinite(y)]
                    if pts:
                        x, y = zip(*pts)
                        ax.scatter(x, y, s=50, color=method_color(method), edgecolors="black", linewidths=0.5,
                                   label=method.upper(), zorder=3)
                ax.set_xlabel(_AXIS_LABELS.get(xk, xk.replace("_", " ") + " (fraction of steps)"))
                ax.set_ylabel(_AXIS_LABELS.get(yk, yk))
                ax.set_title(task, fontsize=10)
                ax.grid(alpha=0.3)
            if axes[0].get_legend_handles_labels()[0]:
                axes[0].legend(fontsize=9, loc="best")
        fig.suptitle("Behaviour map: each point is one member's gait (deterministic evaluation episodes)",
                     fontsize=12, wrap=True)
        fig.tight_layout()
    return save_figure(fig, path)


#: ``ipd-plot``: one marker shape and line style per run (colours belong to members).
RUN_MARKERS = "osD^vP*X"
RUN_LINESTYLES = ("-", "--", ":", "-.")


@dataclass
class RunPoints:
    """One run of :func:`population_overview`: its members' points and training curves."""

    label: str  #: e.g. ``"IPD (hopper-ipd)"``
    threshold: float | None  #: r0, drawn as a vertical line (``None``: a method without one)
    indices: Sequence[int]  #: the members' indices
    uniqueness: Sequence[float | None]  #: x of each member (``None``: not drawn)
    returns: Sequence[float | None]  #: y of each member (``None``: not drawn)
    curves: Mapping[int, MemberCurve]  #: each member's training return per iteration, by member index


def population_overview(runs: Sequence[RunPoints], path: Path | str, *, task: str, uniqueness: str) -> Path:
    """Left: every member at (uniqueness, evaluation return), labelled, with each run's r0; right:
    each member's training return. A colour per member index (the same in both panels), a
    marker shape and line style per run.

    :param runs: the runs, in the order given on the command line.
    :param path: the PNG to write.
    :param task: the runs' task (for the title).
    :param uniqueness: ``"min"`` or ``"mean"``: which uniqueness the x axis is (for its label).
    """
    fig, (scatter, curves) = plt.subplots(1, 2, figsize=(13, 4.8))
    member_colour = plt.get_cmap("tab10")
    drawn: set[float] = set()
    for n, run in enumerate(runs):
        marker, style = RUN_MARKERS[n % len(RUN_MARKERS)], RUN_LINESTYLES[n % len(RUN_LINESTYLES)]
        # The legend shows the run's marker in grey: colours belong to members.
        scatter.scatter([], [], color="lightgrey", marker=marker, s=55, edgecolors="black", linewidths=0.5,
                        label=run.label)
        for index, x, y in zip(run.indices, run.uniqueness, run.returns):
            if x is None or y is None:
                continue
            colour = member_colour(int(index) % 10)
            scatter.scatter([x], [y], color=colour, marker=marker, s=55, edgecolors="black", linewidths=0.5)
            scatter.annotate(f"m{index}", (x, y), textcoords="offset points", xytext=(5, 4), fontsize=8, color=colour)
        if run.threshold is not None and run.threshold not in drawn:
            drawn.add(run.threshold)
            scatter.axvline(run.threshold, color="grey", ls=style, lw=1, label=f"r0 = {run.threshold:g} ({run.label})")
        for index, curve in run.curves.items():
            curves.plot(curve.steps, curve.returns, color=member_colour(int(index) % 10), ls=style, lw=1.2,
                        label=curve.label)
    scatter.set_xlabel(f"uniqueness ({uniqueness} D^rho to the other members)")
    scatter.set_ylabel("evaluation return (deterministic episodes)")
    scatter.set_title(f"{task}: performance vs uniqueness")
    scatter.legend(fontsize=8)
    curves.set_xlabel("environment steps (per member)")
    curves.set_ylabel("training episode return")
    curves.set_title("learning curves (colour: member, line style: run)")
    if curves.get_lines():
        curves.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120, close=False)


#: Up to this many cells, each point is labelled with its cell's name; beyond, with its number and a key.
_NAMED_CELLS = 6

#: A sweep cell's point: (cell, method, x, x_low, x_high, {form: (y, y_low, y_high)}); ``None``: not measured.
SweepPoint = tuple[str, str, "float | None", "float | None", "float | None", Mapping[str, tuple]]


def sweep_cells_figure(
    points: Sequence[SweepPoint],
    baseline: Mapping[str, tuple[float, float, float]],
    path: Path | str,
    *,
    task: str,
) -> Path:
    """A sweep's cells: each at (relative state diversity, return), both 95 % intervals drawn;
    one panel for the evaluation return, one for the final training return (the paper's form).

    PPO sits at x = 1 by definition; its return interval is the grey band. A point right of the
    dashed line is more diverse in state than PPO's seeds are; above the band, it returns more.

    :param points: one per cell and method: ``(cell, method, x, x_low, x_high, {form: (y, low, high)})``,
        ``form`` ``"eval_return"`` or ``"final_return"``.
    :param baseline: ``{form: (y, low, high)}`` of PPO.
    :param path: the PNG to write.
    :param task: the task, for the title.
    """
    forms = (("eval_return", "evaluation return (kept checkpoint)"), ("final_return", "final training return"))
    cells = list(dict.fromkeys(p[0] for p in points))
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, max(len(cells), 1)))
    with plt.rc_context({"font.size": 11}):
        fig, axes = _panels(2, width=7.0, height=5.5, max_cols=2)
        for ax, (form, label) in zip(axes, forms):
            if form in baseline:
                y, y0, y1 = baseline[form]
                ax.axhspan(y0, y1, color=method_color("ppo"), alpha=0.15, lw=0, label="PPO, 95 % interval")
                ax.axhline(y, color=method_color("ppo"), lw=1)
            ax.axvline(1.0, color="black", ls="--", lw=1, label="PPO's state diversity (x = 1)")
            for cell, method, x, x0, x1, ys in points:
                y, y0, y1 = ys.get(form, (None, None, None))
                if x is None or y is None:
                    continue
                colour = colours[cells.index(cell)]
                ax.errorbar([x], [y], xerr=[[x - x0], [x1 - x]], yerr=[[y - y0], [y1 - y]], fmt="o", ms=7,
                            color=colour, mec="black", capsize=3, lw=1.2, zorder=3, alpha=0.9)
                name = cell if len({p[1] for p in points}) == 1 else f"{cell} {method}"
                # Many cells' names overlap: then each point gets its number, and the key names them.
                ax.annotate(name if len(cells) <= _NAMED_CELLS else str(cells.index(cell) + 1), (x, y),
                            textcoords="offset points", xytext=(5, 5), fontsize=8 if len(cells) <= _NAMED_CELLS else 9,
                            fontweight="normal" if len(cells) <= _NAMED_CELLS else "bold")
            ax.set_xlabel("relative state diversity (min state distance to own population / PPO's)")
            ax.set_ylabel(label)
            ax.set_title(f"{task}: {label}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=9, loc="best")
        fig.suptitle("A point per sweep cell (population mean); bars: bootstrap 95 % intervals over members",
                     fontsize=11)
        if len(cells) > _NAMED_CELLS:
            names = [f"{i + 1}: {cell}" for i, cell in enumerate(cells)]
            per_line = math.ceil(len(names) / math.ceil(len(names) / 6))
            key = "\n".join("   ".join(names[i:i + per_line]) for i in range(0, len(names), per_line))
            fig.text(0.5, 0.01, key, ha="center", va="bottom", fontsize=9)
            fig.tight_layout(rect=(0, 0.06, 1, 1))
        else:
            fig.tight_layout()
    return save_figure(fig, path, dpi=PRINT_DPI // 2 + 20)
