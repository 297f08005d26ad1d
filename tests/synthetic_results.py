"""Synthetic impact outputs (metrics.json, run.h5) for the figure, table and claim tests.

Hand-made stand-ins for what the impact stage writes (soilimpact.impact), following its
contract: ``synthetic_metrics`` gives the keys of metrics.json, ``write_synthetic_run`` a
run.h5 with the layout read by soilimpact.results.read_snapshot. They are test inputs
only: never results.
"""
import json
import math

import h5py
import numpy as np

PAPER = {"a": 0.11, "b": 0.17, "rho": 1.8}
SI = {"a": 1.1e-7, "b": 1.7e-7, "rho": 1800.0}
VELOCITIES = [1.0, 2.0, 3.0, 4.0, 5.0]


def eps1_by_hand(v, p):
    """Eq. 12 written out again (not soilimpact.theory), |eps1|."""
    return (p["a"] / p["b"]) * (1.0 - math.exp(-p["b"] * math.sqrt(p["rho"] / p["a"]) * v))


def ratio_by_hand(v, p):
    """Eq. 17 written out again."""
    e = eps1_by_hand(v, p)
    return math.sqrt(e / (e + p["rho"] * v * v * (p["a"] + p["b"] * e)))


def profile(length_mm, d0_mm, d_top_mm, slab_mm=4.0):
    """A mushroom profile: d0 along the column, widening to d_top over the top 3 slabs."""
    n = int(math.ceil(length_mm / slab_mm))
    z = [length_mm - (k + 0.5) * slab_mm for k in range(n)][::-1]
    top_centre = length_mm - 0.5 * slab_mm
    d = [d0_mm + (d_top_mm - d0_mm) * math.exp(-(top_centre - zk) / slab_mm) for zk in z]
    return {"z_mm": z, "d_mm": d}


def synthetic_metrics(v0, eps1, d0_over_d, *, L0_mm=150.0, d0_mm=20.0, n_splashed=0,
                      splashed_mass_fraction=0.0, mushroom=True, slab_mm=4.0, **overrides):
    """A metrics.json dict with the contract keys (values invented, consistent with each
    other: axial deformation = eps1 L0, d = d0 / (d0/d), profile top = d)."""
    d_mm = None if d0_over_d is None else d0_mm / d0_over_d
    L = L0_mm * (1 - eps1) if eps1 is not None else L0_mm
    prof = profile(L, d0_mm, d_mm if (mushroom and d_mm) else d0_mm, slab_mm)
    m = {
        "v0_m_s": float(v0), "eps1": eps1, "eps1_residual": None if eps1 is None else 0.8 * eps1,
        "axial_deformation_mm": None if eps1 is None else eps1 * L0_mm,
        "axial_deformation_residual_mm": None if eps1 is None else 0.8 * eps1 * L0_mm,
        "d0_over_d": d0_over_d,
        "d0_over_d_residual": None if d0_over_d is None else min(1.0, 1.02 * d0_over_d),
        "d0_mm": d0_mm, "d_mm": d_mm, "d_residual_mm": d_mm,
        "mushroom_profile": prof, "n_splashed": n_splashed,
        "splashed_mass_fraction": splashed_mass_fraction, "peak_force_N": 100.0 * v0,
        "impact_duration_s": 1e-3, "time_to_zero_velocity_s": 5e-4,
        "energy_balance_error": 1e-4, "energy": {"kinetic_J": 0.0}, "n_pebbles": 600,
        "steps": 1000, "dt_s": 1e-7, "wall_s": 1.0, "free_flight_skipped_s": 0.01,
        "column_length_mm": L0_mm, "slab_mm": slab_mm,
        "definitions": {"eps1": "synthetic test value"},
    }
    for key in ("eps1", "d0_over_d"):
        if m[key] is None:
            m[f"{key}_note"] = f"synthetic: {key} undefined on purpose"
    m.update(overrides)
    return m


def write_metrics(path, metrics):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(metrics, indent=1))
    return path


def _lattice_column(length_m, radius_m, r_ball):
    step = 2 * r_ball
    g = np.arange(-radius_m + r_ball, radius_m - r_ball + 1e-12, step)
    x, y = np.meshgrid(g, g, indexing="ij")
    inside = np.hypot(x, y) <= radius_m - r_ball + 1e-12
    layer = np.column_stack([x[inside], y[inside]])
    zs = np.arange(r_ball, length_m - r_ball + 1e-12, step)
    return np.array([[px, py, z] for z in zs for px, py in layer])


def write_synthetic_run(path, eps1, d0_over_d, *, length_mm=40.0, radius_mm=6.0,
                        ball_radius_mm=1.0, labels=("initial", "zero_velocity", "final"),
                        n_pebbles=20):
    """run.h5 in the impact stage's layout: a lattice column, shortened by eps1 and widened
    at the top to d0 / (d0/d), with an impactor of ``n_pebbles`` above it (body 0)."""
    r = ball_radius_mm * 1e-3
    pos0 = _lattice_column(length_mm * 1e-3, radius_mm * 1e-3, r)
    n = pos0.shape[0]
    top0 = pos0[:, 2].max()
    deformed = pos0.copy()
    deformed[:, 2] *= 1 - eps1
    top = deformed[:, 2].max()
    bulge = (1 / d0_over_d - 1) * np.exp(-(top - deformed[:, 2]) / (2 * r))
    deformed[:, :2] *= (1 + bulge)[:, None]
    face = top + r
    peb = np.column_stack([np.linspace(-radius_mm, radius_mm, n_pebbles) * 1e-3,
                           np.zeros(n_pebbles), np.full(n_pebbles, face + r)])
    states = {"initial": (0, np.vstack([pos0, peb + [0, 0, top0 - top + 0.05]])),
              "first_contact": (5, np.vstack([pos0, peb + [0, 0, top0 - top]])),
              "zero_velocity": (10, np.vstack([deformed, peb])),
              "final": (20, np.vstack([deformed, peb + [0, 0, 1e-3]]))}
    ref = states["initial"][1]
    radius = np.full(n + n_pebbles, r)
    body = np.concatenate([np.full(n, -1), np.zeros(n_pebbles, int)])
    bottoms = {lab: float((p[n:, 2] - r).min()) for lab, (_, p) in states.items()}
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "soilimpact-impact-run"
        f.attrs["format_version"] = 1
        f.attrs["n_column_balls"] = n
        ts = f.create_group("timeseries")
        ts["step"] = np.array([states[k][0] for k in states])
        ts["impactor_bottom_z_m"] = np.array([bottoms[k] for k in states])
        sg = f.create_group("snapshots")
        for lab in labels:
            step, p = states[lab]
            g = sg.create_group(lab)
            g.attrs["time_s"] = 1e-4 * step
            g.attrs["step"] = step
            g["pos_m"] = p
            g["radius_m"] = radius
            g["displacement_m"] = p - ref
            g["body"] = body
    return {"n_column": n, "face_zero_velocity_m": bottoms["zero_velocity"], "top_m": top}
