"""Read the impact stage's outputs back for figures and tables (no DEM, no numba).

Two readers, each the only place that knows its file's layout:

* ``load_metrics(paths)``: the ``impact/v{v}/metrics.json`` files, sorted by v0.
* ``read_snapshot(run_h5)``: the column balls of one snapshot of ``impact/v{v}/run.h5``.

run.h5 layout (written by ``soilimpact.stages.impact.files.write_run``, root attribute
``format = "soilimpact-impact-run"``, ``format_version = 1``; SI units):

    /snapshots/<label>/            label: initial, first_contact, zero_velocity, final
        attrs time_s, step
        pos_m (n, 3)               centres of every ball (column balls first, then pebbles)
        radius_m (n,)
        displacement_m (n, 3)      since the start of the impact stage
        body (n,)                  < 0: column ball; >= 0: pebble of the impactor clump
    /timeseries/step, /timeseries/impactor_bottom_z_m   (to locate the impactor face)
    root attrs n_column_balls

If that layout changes, ``read_snapshot`` is what to adapt.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import h5py
import numpy as np

#: Snapshots Fig. 4 prefers, in order: the paper's end of impact, then the residual state.
SNAPSHOT_PREFERENCE = ("zero_velocity", "final")


def load_metrics(paths: Iterable) -> list[dict]:
    """The metrics.json files as dicts, sorted by ``v0_m_s``; each gets ``_path``."""
    out = []
    for path in paths:
        with open(path, encoding="utf-8") as handle:
            metrics = json.load(handle)
        if "v0_m_s" not in metrics:
            raise ValueError(f"{path}: metrics file without v0_m_s")
        metrics["_path"] = str(path)
        out.append(metrics)
    return sorted(out, key=lambda m: float(m["v0_m_s"]))


def value(metrics: dict, key: str):
    """metrics[key] as float, or None when absent or null (JSON null, NaN)."""
    raw = metrics.get(key)
    if raw is None:
        return None
    x = float(raw)
    return x if np.isfinite(x) else None


def note(metrics: dict, key: str) -> str:
    """Why ``key`` is null: the ``<key>_note`` of the metrics, or a generic reason."""
    text = metrics.get(f"{key}_note")
    if text:
        return str(text)
    return f"{key} missing from the metrics" if key not in metrics else f"{key} is null"


def read_snapshot(path, labels: Sequence[str] = SNAPSHOT_PREFERENCE) -> dict | None:
    """The column balls of the first snapshot of ``labels`` present in run.h5.

    Returns dict label, time_s, pos_m (n, 3), radius_m (n,), displacement_m (n, 3) of the
    column balls only, and impactor_bottom_z_m (the impactor's lowest point at that
    instant; None if not recorded). None if the file holds none of the labels.
    """
    with h5py.File(path, "r") as f:
        snaps = f.get("snapshots")
        label = next((lab for lab in labels if snaps is not None and lab in snaps), None)
        if label is None:
            return None
        g = snaps[label]
        pos = np.asarray(g["pos_m"], float)
        radius = np.asarray(g["radius_m"], float)
        if "body" in g:
            column = np.asarray(g["body"]) < 0
        else:
            column = np.zeros(radius.shape[0], bool)
            column[: int(f.attrs["n_column_balls"])] = True
        if "displacement_m" in g:
            disp = np.asarray(g["displacement_m"], float)
        elif "initial" in snaps:
            disp = pos - np.asarray(snaps["initial"]["pos_m"], float)
        else:
            disp = np.full_like(pos, np.nan)
        step = g.attrs.get("step")
        face = None
        ts = f.get("timeseries")
        if ts is not None and "impactor_bottom_z_m" in ts and step is not None:
            hit = np.flatnonzero(np.asarray(ts["step"]) == step)
            if hit.size:
                face = float(np.asarray(ts["impactor_bottom_z_m"])[hit[-1]])
        if face is None and (~column).any():
            face = float((pos[~column, 2] - radius[~column]).min())
        return {"label": label, "time_s": float(g.attrs.get("time_s", np.nan)),
                "pos_m": pos[column], "radius_m": radius[column],
                "displacement_m": disp[column], "impactor_bottom_z_m": face,
                "path": str(Path(path))}


def by_velocity(metrics_list: Iterable[dict]) -> list[tuple[float, list[dict]]]:
    """The metrics of all replicates grouped by ``v0_m_s``: [(v0, [metrics, ...])], by v0;
    within a velocity in the order given (replicate 0 first)."""
    groups: dict[float, list[dict]] = {}
    for m in metrics_list:
        groups.setdefault(float(m["v0_m_s"]), []).append(m)
    return sorted(groups.items())


def ensemble(ms: Sequence[dict], key: str) -> tuple[float | None, float | None, int]:
    """(mean, sample standard deviation, n) of ``key`` over the replicates where it is
    defined; the deviation is None below two values, everything None at none."""
    xs = [x for x in (value(m, key) for m in ms) if x is not None]
    if not xs:
        return None, None, 0
    mean = float(np.mean(xs))
    std = float(np.std(xs, ddof=1)) if len(xs) > 1 else None
    return mean, std, len(xs)
