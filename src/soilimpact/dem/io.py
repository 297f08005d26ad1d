"""HDF5 state files: the full model (balls, clumps, walls, contact histories, bonds), the
run controls and the energy, restartable to the bit, plus provenance (config, seed, code
version) and a unit on every dataset. XDMF beside a file lets ParaView open the balls.

Files are written under a temporary name and renamed, so a killed run never leaves a
half-written file that looks complete; a truncated or foreign file is refused with a
message naming it.
"""
import contextlib
import json
import os
from dataclasses import asdict, fields

import h5py
import numpy as np

from .engine import ContactParams, Simulation
from .state import Model

FORMAT = "soilimpact-dem-state"
FORMAT_VERSION = 1

_UNITS = (("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_kg_m2_s", "kg m^2/s"), ("_kg_m2", "kg m^2"),
          ("_kg", "kg"), ("_N_m", "N m"), ("_N", "N"), ("_m", "m"))


def unit_of(name):
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return "1"


class StateFileError(RuntimeError):
    """A state file is missing, truncated or not one of ours."""


def save_state(path, sim, meta=None, extra=None):
    """Write ``sim`` (model + controls + energy) to ``path`` atomically.

    meta: provenance attributes (config text, seed, code version, stage...), stored as HDF5
    attributes of the root (dicts and lists as JSON). extra: {name: array} datasets stored
    under /extra (e.g. time series), each given a unit from its name.
    """
    tmp = f"{path}.tmp{os.getpid()}"
    m = sim.model
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["units"] = "SI: m, kg, s, N, J, rad; per-dataset 'unit' attribute"
            for k, v in (meta or {}).items():
                f.attrs[k] = v if isinstance(v, (str, int, float, np.number)) else json.dumps(v)
            g = f.create_group("model")
            for name in m.array_fields():
                d = g.create_dataset(name, data=getattr(m, name))
                d.attrs["unit"] = unit_of(name)
            g.attrs["time_s"] = m.time_s
            g.attrs["step"] = m.step
            s = f.create_group("simulation")
            s.attrs["params"] = json.dumps(asdict(sim.params))
            s.attrs["gravity_m_s2"] = sim.gravity
            s.attrs["local_damping"] = sim.local_damping
            s.attrs["timestep_safety"] = sim.timestep_safety
            s.attrs["steps_per_contact"] = sim.steps_per_contact
            s.attrs["skin_m"] = sim.skin_m
            s.attrs["rebuild_clearance_m"] = sim.rebuild_clearance_m
            s.attrs["max_overlap_fraction"] = sim.max_overlap_fraction
            s.attrs["fixed_dt"] = -1.0 if sim.fixed_dt is None else float(sim.fixed_dt)
            s.attrs["dt_s"] = sim.dt_s
            s.create_dataset("energy_J", data=sim.energy).attrs["unit"] = "J"
            s.create_dataset("fmag_N", data=sim.fmag).attrs["unit"] = "N"
            if extra:
                x = f.create_group("extra")
                for k, v in extra.items():
                    x.create_dataset(k, data=np.asarray(v)).attrs["unit"] = unit_of(k)
            f.attrs["complete"] = 1          # written last: absent in a truncated file
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _open_checked(path):
    if not os.path.exists(path):
        raise StateFileError(f"{path}: no such state file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise StateFileError(
            f"{path}: not a readable HDF5 file (truncated or foreign?): {exc}") from exc
    if f.attrs.get("format") != FORMAT or "complete" not in f.attrs:
        f.close()
        raise StateFileError(f"{path}: not a complete {FORMAT} file (foreign or truncated)")
    return f


def load_state(path):
    """Read a state file; returns (Simulation, meta dict, extra dict)."""
    with _open_checked(path) as f:
        g = f["model"]
        kw = {}
        names = {fl.name for fl in fields(Model)}
        for name in g:
            if name in names:
                kw[name] = g[name][()]
        # (files written before rolling resistance: no rolling moments, zero histories)
        if "pair_rmom_N_m" not in kw and "pair_i" in kw:
            kw["pair_rmom_N_m"] = np.zeros((kw["pair_i"].shape[0], 3))
        if "wrmom_N_m" not in kw and "wshear_N" in kw:
            kw["wrmom_N_m"] = np.zeros(kw["wshear_N"].shape)
        missing = [n for n in Model().array_fields() if n not in kw]
        if missing:
            raise StateFileError(f"{path}: state lacks datasets {missing}")
        model = Model(**kw)
        model.time_s = float(g.attrs["time_s"])
        model.step = int(g.attrs["step"])
        s = f["simulation"]
        params = ContactParams(**json.loads(s.attrs["params"]))
        fixed_dt = float(s.attrs["fixed_dt"])
        sim = Simulation(model, params, gravity_m_s2=s.attrs["gravity_m_s2"],
                         local_damping=float(s.attrs["local_damping"]),
                         timestep_safety=float(s.attrs["timestep_safety"]),
                         # (files written before the contact-duration bound: its default)
                         steps_per_contact=float(s.attrs.get("steps_per_contact", 20.0)),
                         skin_m=float(s.attrs["skin_m"]),
                         # (files written before the flight clearance: off)
                         rebuild_clearance_m=float(s.attrs.get("rebuild_clearance_m", 0.0)),
                         max_overlap_fraction=float(s.attrs["max_overlap_fraction"]),
                         dt_s=None if fixed_dt < 0 else fixed_dt,
                         energy=s["energy_J"][()], restore_dt_s=float(s.attrs["dt_s"]))
        sim.fmag = s["fmag_N"][()]
        meta = {k: _decode(v) for k, v in f.attrs.items()}
        extra = {k: f["extra"][k][()] for k in f["extra"]} if "extra" in f else {}
    return sim, meta, extra


def _decode(v):
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, str) and v[:1] in "[{":
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v.item() if isinstance(v, np.generic) else v


def xdmf_grid(name, time_s, n, group, shared=None, vectors=("displacement_m", "vel_m_s"),
              scalars=("radius_m", "ball_id")):
    """One ball grid for write_xdmf: positions ``<group>/pos_m`` and the attributes that are
    present, each read from ``group`` unless ``shared`` (name -> HDF5 path) says otherwise
    (per-run constants such as the radii, stored once for many frames)."""
    shared = shared or {}
    attrs = [(a, shared.get(a, f"{group}/{a}"), "Vector") for a in vectors]
    attrs += [(a, shared.get(a, f"{group}/{a}"), "Scalar") for a in scalars]
    return {"name": name, "time_s": float(time_s), "n": int(n), "pos": f"{group}/pos_m",
            "attributes": attrs}


def write_xdmf(h5_path, xdmf_path, grids):
    """XDMF 3 (ParaView) description of ball states stored in ``h5_path``: one temporal
    collection, the grids in the order given (ParaView plays them by their times).

    grids: dicts of ``xdmf_grid``, or (name, time_s, n_points, h5 group path) tuples whose
    group holds ``pos_m`` (n, 3), ``radius_m``, ``displacement_m`` (n, 3) and ``ball_id``.
    Each dataset's shape and precision are read from the file.
    """
    rel = os.path.basename(h5_path)
    parts = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
             '<Grid Name="impact" GridType="Collection" CollectionType="Temporal">']
    grids = [g if isinstance(g, dict) else xdmf_grid(*g, vectors=("displacement_m",))
             for g in grids]
    with h5py.File(h5_path, "r") if grids else contextlib.nullcontext() as f:
        def item(path):
            d = f[path]
            ntype = "Int" if d.dtype.kind in "iu" else "Float"
            dims = " ".join(str(x) for x in d.shape)
            return (f'<DataItem Dimensions="{dims}" NumberType="{ntype}" '
                    f'Precision="{d.dtype.itemsize}" Format="HDF">{rel}:{path}</DataItem>')

        for g in grids:
            n = g["n"]
            parts += [f'<Grid Name="{g["name"]}" GridType="Uniform">',
                      f'<Time Value="{g["time_s"]:.9g}"/>',
                      f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>',
                      '<Geometry GeometryType="XYZ">', item(g["pos"]), "</Geometry>"]
            for attr, path, kind in g["attributes"]:
                if path not in f:
                    continue
                parts += [f'<Attribute Name="{attr}" AttributeType="{kind}" Center="Node">',
                          item(path), "</Attribute>"]
            parts.append("</Grid>")
    parts += ["</Grid>", "</Domain>", "</Xdmf>"]
    tmp = f"{xdmf_path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        fh.write("\n".join(parts) + "\n")
    os.replace(tmp, xdmf_path)
