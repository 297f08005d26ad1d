"""The files of the impact stage: run.h5 (time series, snapshots, frames, provenance),
the XDMF grids of run.xdmf, metrics.json, and the outputs of a run stopped by a blow-up.

run.h5 (root attribute ``format`` = RUN_FORMAT, ``format_version`` = 1; SI units, each
dataset with a ``unit`` attribute) is read back by ``soilimpact.analysis.results`` and
``soilimpact.outputs.animation``; their docstrings give its layout. Every file is written
at a temporary name and renamed into place, so a killed job leaves none that looks complete.
"""
import contextlib
import json
import math
import os

import h5py
import numpy as np

from soilimpact.dem import energy as en
from soilimpact.dem.io import write_xdmf, xdmf_grid
from soilimpact.stages.atomic import atomic_write

from .run import SERIES_UNITS

RUN_FORMAT = "soilimpact-impact-run"


def _unit(name):
    for suffix, unit in (("_m_s", "m/s"), ("_kg_m2", "kg m^2"), ("_kg", "kg"), ("_N", "N"),
                         ("_J", "J"), ("_rad", "rad"), ("_s", "s"), ("_m", "m")):
        if name.endswith(suffix):
            return unit
    return "1"


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


# metrics.json keys that are wall-clock measurements (they differ between two otherwise
# bit-identical runs, a resumed one included); run.h5 holds none
WALL_CLOCK_KEYS = ("wall_s",)


@contextlib.contextmanager
def _run_file(path, attrs):
    """An open run.h5 at a temporary name with the format and provenance attributes
    (non-scalars as JSON); renamed onto ``path`` when the block ends without error."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = RUN_FORMAT
            f.attrs["format_version"] = 1
            f.attrs["units"] = "SI: m, kg, s, N, J, rad; per-dataset 'unit' attribute"
            for k, v in attrs.items():
                f.attrs[k] = v if isinstance(v, (str, int, float, np.number)) else \
                    json.dumps(v, default=_json_default)
            yield f
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_run(path, run, attrs):
    """run.h5: /timeseries, /snapshots/<label>, provenance attributes; atomic."""
    with _run_file(path, attrs) as f:
        f.attrs["events"] = json.dumps(run.events)
        f.attrs["stop_reason"] = run.stop_reason
        f.attrs["free_flight_skipped_s"] = run.free_flight_skipped_s
        f.attrs["n_column_balls"] = run.n_column
        f.attrs["energy_start_J"] = json.dumps(en.as_dict(run.energy_start))
        f.attrs["energy_end_J"] = json.dumps(en.as_dict(run.energy_end))
        g = f.create_group("timeseries")
        for k, v in run.series.items():
            g.create_dataset(k, data=v).attrs["unit"] = SERIES_UNITS.get(k, _unit(k))
        sg = f.create_group("snapshots")
        for label, snap in run.snapshots.items():
            h = sg.create_group(label)
            h.attrs["time_s"] = snap["time_s"]
            h.attrs["step"] = snap["step"]
            for k, v in snap.items():
                if isinstance(v, np.ndarray):
                    h.create_dataset(k, data=v).attrs["unit"] = _unit(k)
        if run.frames:
            _write_frames(f, run, attrs["impactor"])
        f.attrs["complete"] = 1


FRAME_SCALARS = ("time_s", "step", "impactor_bottom_z_m", "impactor_vz_m_s")


def _write_frames(f, run, impactor):
    """/frames: per-run constants, one index array per scalar, and /frames/<kkkk>/ groups
    of every ball's pos_m, vel_m_s, displacement_m (float32: ParaView and animations)."""
    g = f.create_group("frames")
    first = run.snapshots["initial"]
    g.attrs.update(n_column=run.n_column, floor_z_m=run.floor_z, length0_m=run.length0_m,
                   impactor_radius_m=impactor["radius_m"],
                   impactor_thickness_m=impactor["thickness_m"],
                   units="SI; displacement since the start of the impact stage")
    for k in ("ball_id", "radius_m", "body"):
        g.create_dataset(k, data=first[k]).attrs["unit"] = _unit(k)
    for k in FRAME_SCALARS:
        g.create_dataset(k, data=np.array([fr[k] for fr in run.frames])).attrs["unit"] = \
            SERIES_UNITS.get(k, _unit(k))
    for i, fr in enumerate(run.frames):
        h = g.create_group(f"{i:04d}")
        h.attrs["time_s"], h.attrs["step"] = fr["time_s"], fr["step"]
        for k in ("pos_m", "vel_m_s", "displacement_m"):
            h.create_dataset(k, data=fr[k]).attrs["unit"] = _unit(k)


def xdmf_grids(run):
    """The grids of run.xdmf: every frame and the named snapshots, in time order (a frame
    at a snapshot's instant is left out: the snapshot holds the same state)."""
    snap_steps = {(snap["step"], snap["time_s"]) for snap in run.snapshots.values()}
    grids = [(snap["time_s"], snap["step"],
              xdmf_grid(label, snap["time_s"], snap["radius_m"].shape[0],
                        f"/snapshots/{label}"))
             for label, snap in run.snapshots.items()]
    shared = {"radius_m": "/frames/radius_m", "ball_id": "/frames/ball_id"}
    grids += [(fr["time_s"], fr["step"],
               xdmf_grid(f"frame_{i:04d}", fr["time_s"], fr["pos_m"].shape[0],
                         f"/frames/{i:04d}", shared))
              for i, fr in enumerate(run.frames)
              if (fr["step"], fr["time_s"]) not in snap_steps]
    return [g for _, _, g in sorted(grids, key=lambda x: (x[0], x[1]))]


#: the measures a blown-up run cannot give (all null, with the reason)
BLOWUP_NULL_KEYS = ("eps1", "axial_deformation_mm", "d0_over_d", "eps1_residual",
                    "axial_deformation_residual_mm", "d0_over_d_residual", "eps1_at_end",
                    "d0_over_d_at_end", "n_splashed", "splashed_mass_fraction",
                    "energy_balance_error", "peak_force_N")


def blowup_outputs(err, v0_m_s, sections, col_cfg, meta, code_version, metrics_path,
                   run_path, xdmf_path, wall_s):
    """Outputs of a run stopped by a numerical blow-up (impact_job's record_blowup):
    metrics.json with stop_reason "blowup", the message and every measure null with it;
    run.h5 with the provenance, ``stop_reason`` = "blowup" and no time series; an XDMF
    with no grids. Nothing in them looks like a finished impact."""
    why = f"the run stopped with a numerical blow-up: {err}"
    metrics = {"v0_m_s": float(v0_m_s), "impactor_shape": sections["impact"]["impactor_shape"],
               "stop_reason": "blowup", "blowup_message": str(err)}
    for k in BLOWUP_NULL_KEYS:
        metrics[k] = None
        metrics[f"{k}_note"] = why
    metrics.update(wall_s=wall_s, code_version=code_version, seed=meta.get("seed"))
    attrs = {"stage": "impact", "v0_m_s": float(v0_m_s), "run_config": sections,
             "column_config": col_cfg, "seed": meta.get("seed", -1),
             "code_version": code_version, "stop_reason": "blowup",
             "blowup_message": str(err)}
    with _run_file(run_path, attrs) as f:
        f.attrs["complete"] = 0                   # no time series: not a finished impact
    write_xdmf(os.fspath(run_path), os.fspath(xdmf_path), [])
    write_metrics(metrics_path, _clean(metrics))
    return metrics


def write_metrics(path, metrics):
    with atomic_write(path) as fh:
        json.dump(metrics, fh, indent=1, default=_json_default, allow_nan=False)
        fh.write("\n")


def _clean(x):
    """NaN/inf -> None so the JSON stays strict."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)) and not math.isfinite(float(x)):
        return None
    return x

