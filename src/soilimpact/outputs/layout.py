"""Layout check of a drawn figure, as a journal reviewer would read it (issue 27).

``layout_problems(fig)`` draws the figure and lists, one sentence each:

* two text artists whose boxes overlap (suptitles, titles, axis labels, tick labels,
  offset texts, annotations and other texts, legends taken as one box each);
* a text artist outside the figure, or over another panel's plotting area;
* a legend that covers a data marker or a data curve (Line2D vertices and markers,
  scatter/ellipse offsets) of any panel it lies over;
* an axis (ticks shown) whose label is missing or carries no unit: the label must end in a
  unit in parentheses or brackets, e.g. ``(mm)``, ``(m/s)``, ``[kPa]``, and ``(–)`` (or
  ``(-)``, ``(1)``) for a dimensionless quantity.

``check_layout(fig)`` raises AssertionError with the whole list. Boxes come from the
renderer (``get_window_extent``) after a full draw, so constrained layout has run.
Only matplotlib's public artist API is used, plus ``Axis._update_ticks`` (the ticks that
are actually drawn).
"""

from __future__ import annotations

import re
from itertools import combinations

import numpy as np
from matplotlib.collections import Collection, LineCollection, PolyCollection
from matplotlib.transforms import Bbox

#: a unit at the end of an axis label: (...) or [...] without "=" (not "(1 = no bulge)")
UNIT_RE = re.compile(r"[(\[]\s*[^()\[\]=]{1,24}\s*[)\]]\s*$")
#: boxes closer than this (pixels at the figure's dpi) are not counted as overlapping
TOLERANCE_PX = 1.0


def _text_ok(t) -> bool:
    return t is not None and t.get_visible() and bool(t.get_text().strip())


def _label(artist, kind: str, owner: str) -> str:
    text = artist.get_text() if hasattr(artist, "get_text") else ""
    text = " ".join(text.split())
    return f"{kind} of {owner}" + (f" '{text[:40]}'" if text else "")


def _axes_name(ax, names) -> str:
    return names.get(id(ax), "axes")


def _all_axes(fig):
    """Every Axes of the figure and its subfigures, with secondary (child) axes."""
    out = []
    for ax in fig.get_axes():
        out.append(ax)
        out.extend(a for a in getattr(ax, "child_axes", []) if a.get_visible())
    return out


def _figures(fig):
    yield fig
    for sub in getattr(fig, "subfigs", []):
        yield from _figures(sub)


def _drawn_ticklabels(axis):
    labels = []
    for tick in axis._update_ticks():
        for lab in (tick.label1, tick.label2):
            if _text_ok(lab):
                labels.append(lab)
    return labels


def _texts(fig, names):
    """[(artist, description, owner axes or None)] of every visible text artist."""
    items = []
    for f in _figures(fig):
        if _text_ok(getattr(f, "_suptitle", None)):
            items.append((f._suptitle, _label(f._suptitle, "suptitle", "figure"), None))
        for attr in ("_supxlabel", "_supylabel"):
            if _text_ok(getattr(f, attr, None)):
                items.append((getattr(f, attr), _label(getattr(f, attr), attr[1:], "figure"), None))
        for t in f.texts:
            if _text_ok(t) and t is not getattr(f, "_suptitle", None):
                items.append((t, _label(t, "text", "figure"), None))
        for leg in f.legends:
            if leg.get_visible():
                items.append((leg, "figure legend", None))
    for ax in _all_axes(fig):
        if not ax.get_visible():
            continue
        name = _axes_name(ax, names)
        for t in (ax.title, ax._left_title, ax._right_title):
            if _text_ok(t):
                items.append((t, _label(t, "title", name), ax))
        if ax.axison:
            for axis, xy in ((ax.xaxis, "x"), (ax.yaxis, "y")):
                if not axis.get_visible():
                    continue
                if _text_ok(axis.label):
                    items.append((axis.label, _label(axis.label, f"{xy} label", name), ax))
                for lab in _drawn_ticklabels(axis):
                    items.append((lab, _label(lab, f"{xy} tick label", name), ax))
                if _text_ok(axis.offsetText):
                    items.append((axis.offsetText,
                                  _label(axis.offsetText, f"{xy} offset", name), ax))
        for t in ax.texts:
            if _text_ok(t):
                items.append((t, _label(t, "annotation", name), ax))
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            items.append((leg, f"legend of {name}", ax))
    return items


def _shrunk(bbox: Bbox, px: float) -> Bbox:
    return Bbox.from_extents(bbox.x0 + px, bbox.y0 + px, bbox.x1 - px, bbox.y1 - px)


def _overlap(a: Bbox, b: Bbox) -> bool:
    a, b = _shrunk(a, TOLERANCE_PX / 2), _shrunk(b, TOLERANCE_PX / 2)
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def _data_points(ax) -> np.ndarray:
    """Display coordinates of the drawn data of ``ax`` inside its plotting area: line
    vertices (curves densified to a few pixels) and markers, collection offsets."""
    pts = []
    for line in ax.get_lines():
        if not line.get_visible():
            continue
        xy = np.asarray(line.get_transform().transform(np.column_stack(line.get_data())), float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if xy.shape[0] == 0:
            continue
        if line.get_linestyle() not in ("None", "none", " ", "") and xy.shape[0] > 1:
            dense = [xy[:1]]
            for p, q in zip(xy[:-1], xy[1:]):
                n = int(min(200, max(1, np.hypot(*(q - p)) // 3)))
                dense.append(p + (q - p) * np.linspace(0, 1, n + 1)[1:, None])
            xy = np.vstack(dense)
        pts.append(xy)
    for coll in ax.collections:
        if not coll.get_visible() or isinstance(coll, (LineCollection, PolyCollection)):
            continue
        if not isinstance(coll, Collection):
            continue
        offsets = np.asarray(coll.get_offsets(), float)
        if offsets.size == 0 or offsets.shape[0] == 1 and not np.any(offsets):
            continue
        xy = coll.get_offset_transform().transform(offsets)
        pts.append(xy[np.all(np.isfinite(xy), axis=1)])
    if not pts:
        return np.zeros((0, 2))
    xy = np.vstack(pts)
    box = ax.get_window_extent()
    inside = ((xy[:, 0] >= box.x0) & (xy[:, 0] <= box.x1)
              & (xy[:, 1] >= box.y0) & (xy[:, 1] <= box.y1))
    return xy[inside]


def _axis_has_ticklabels(axis) -> bool:
    return axis.get_visible() and bool(_drawn_ticklabels(axis))


#: the resolutions the figure is checked at: its own and that of plots.save_figure's PNG
#: (constrained layout can place nested subfigures differently at another dpi)
CHECK_DPIS = (None, 200)


def layout_problems(fig, dpis=CHECK_DPIS) -> list[str]:
    """Everything wrong with the layout of ``fig`` (see module doc) at each of ``dpis``
    (None: the figure's own); [] when clean."""
    own = fig.dpi
    problems: list[str] = []
    try:
        for dpi in dpis:
            fig.set_dpi(own if dpi is None else dpi)
            for p in _problems_now(fig):
                if p not in problems:
                    problems.append(p)
    finally:
        fig.set_dpi(own)
        fig.canvas.draw()
    return problems


def _problems_now(fig) -> list[str]:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    axes = [ax for ax in _all_axes(fig) if ax.get_visible()]
    names = {}
    for k, ax in enumerate(axes):
        title = " ".join(ax.title.get_text().split())[:30]
        names[id(ax)] = f"axes {k}" + (f" '{title}'" if title else "")
    problems = []
    items = [(a, d, o, a.get_window_extent(renderer)) for a, d, o in _texts(fig, names)]
    items = [(a, d, o, b) for a, d, o, b in items if b.width > 0 and b.height > 0]
    figbox = fig.bbox
    for _, desc, _, box in items:
        if (box.x0 < figbox.x0 - TOLERANCE_PX or box.y0 < figbox.y0 - TOLERANCE_PX
                or box.x1 > figbox.x1 + TOLERANCE_PX or box.y1 > figbox.y1 + TOLERANCE_PX):
            problems.append(f"{desc} runs outside the figure")
    for (_, da, _, ba), (_, db, _, bb) in combinations(items, 2):
        if _overlap(ba, bb):
            problems.append(f"{da} overlaps {db}")
    # a text over a panel it does not belong to (colour bars and secondary axes are their
    # own panels; a panel's own child axes share its area)
    areas = [(ax, ax.get_window_extent(renderer)) for ax in axes if ax.axison]
    for _artist, desc, owner, box in items:
        for ax, area in areas:
            if ax is owner or (owner is not None and ax in getattr(owner, "child_axes", [])):
                continue
            if owner is not None and owner in getattr(ax, "child_axes", []):
                continue
            if _overlap(box, area):
                problems.append(f"{desc} lies over the plotting area of {names[id(ax)]}")
    # legends over data
    legends = [(a, d, b) for a, d, _, b in items if hasattr(a, "legend_handles")]
    for _leg, desc, box in legends:
        for ax in axes:
            xy = _data_points(ax)
            if xy.size == 0:
                continue
            inside = ((xy[:, 0] > box.x0) & (xy[:, 0] < box.x1)
                      & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1))
            if inside.any():
                problems.append(f"{desc} covers {int(inside.sum())} data points of "
                                f"{names[id(ax)]}")
    # units
    for ax in axes:
        if not ax.axison:
            continue
        for axis, xy in ((ax.xaxis, "x"), (ax.yaxis, "y")):
            if not _axis_has_ticklabels(axis):
                continue
            text = " ".join(axis.label.get_text().split()) if axis.label.get_visible() else ""
            if not text:
                if not _shared_label_elsewhere(fig, ax, xy):
                    problems.append(f"{xy} axis of {names[id(ax)]} has no label")
            elif not UNIT_RE.search(text):
                problems.append(f"{xy} label of {names[id(ax)]} carries no unit: '{text}'")
    return problems


def _shared_label_elsewhere(fig, ax, xy) -> bool:
    """An unlabelled axis is fine when a panel sharing it carries the label (a row or
    column of panels labelled once) or the figure has a sup-label for it."""
    for f in _figures(fig):
        if _text_ok(getattr(f, f"_sup{xy}label", None)):
            return True
    group = ax.get_shared_x_axes() if xy == "x" else ax.get_shared_y_axes()
    for other in group.get_siblings(ax):
        if other is not ax:
            label = (other.xaxis if xy == "x" else other.yaxis).label
            if _text_ok(label):
                return True
    return False


def check_layout(fig) -> None:
    """Raise AssertionError listing every layout problem of ``fig``."""
    problems = layout_problems(fig)
    if problems:
        raise AssertionError(f"{len(problems)} layout problems:\n  " + "\n  ".join(problems))
