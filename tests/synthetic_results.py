"""Synthetic impact outputs (metrics.json, run.h5) for the figure, table and claim tests.

Hand-made stand-ins for what the impact stage writes (soilimpact.stages.impact), following its
contract: ``synthetic_metrics`` gives the keys of metrics.json, ``write_synthetic_run`` a
run.h5 with the layout read by soilimpact.analysis.results.read_snapshot and, with ``n_frames``,
the /frames of the animation (soilimpact.outputs.animation.read_frames). They are test inputs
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
    """Eq. 12 written out again (not soilimpact.analysis.theory), |eps1|."""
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


def synthetic_speed(v0, x_stop_m, decay_length_m, n=60):
    """Impactor speed against penetration for the metrics' ``speed_vs_penetration``: the
    thrown-aside decay v0 exp(-x/lambda), brought to zero at ``x_stop_m`` (the strength of
    the column) by the factor sqrt(1 - (x/x_stop)^4). Lists in mm and m/s."""
    x = np.linspace(0.0, x_stop_m, n)
    v = v0 * np.exp(-x / decay_length_m) * np.sqrt(np.clip(1 - (x / x_stop_m) ** 4, 0, None))
    return {"penetration_mm": [float(t) for t in 1e3 * x], "speed_m_s": [float(t) for t in v]}


def synthetic_metrics(v0, eps1, d0_over_d, *, L0_mm=150.0, d0_mm=20.0, n_splashed=0,
                      splashed_mass_fraction=0.0, mushroom=True, slab_mm=4.0,
                      decay_length_mm=150.0, **overrides):
    """A metrics.json dict with the contract keys (values invented, consistent with each
    other: axial deformation = eps1 L0, d = d0 / (d0/d), profile top = d, the impactor's
    speed falling to zero at the penetration eps1 L0, see ``synthetic_speed``)."""
    d_mm = None if d0_over_d is None else d0_mm / d0_over_d
    L = L0_mm * (1 - eps1) if eps1 is not None else L0_mm
    prof = profile(L, d0_mm, d_mm if (mushroom and d_mm) else d0_mm, slab_mm)
    speed = ({"penetration_mm": [], "speed_m_s": []} if eps1 is None or eps1 <= 0 else
             synthetic_speed(v0, eps1 * L0_mm * 1e-3, decay_length_mm * 1e-3))
    m = {
        "v0_m_s": float(v0), "eps1": eps1, "eps1_residual": None if eps1 is None else 0.8 * eps1,
        "axial_deformation_mm": None if eps1 is None else eps1 * L0_mm,
        "axial_deformation_residual_mm": None if eps1 is None else 0.8 * eps1 * L0_mm,
        "d0_over_d": d0_over_d,
        "d0_over_d_residual": None if d0_over_d is None else min(1.0, 1.02 * d0_over_d),
        "d0_mm": d0_mm, "d_mm": d_mm, "d_residual_mm": d_mm,
        "mushroom_profile": prof, "mushroom_profile_residual": prof,
        "speed_vs_penetration": speed, "n_splashed": n_splashed,
        "splashed_mass_fraction": splashed_mass_fraction, "peak_force_N": 100.0 * v0,
        "impact_duration_s": 1e-3, "time_to_zero_velocity_s": 5e-4,
        "energy_balance_error": 1e-4, "energy": {"kinetic_J": 0.0}, "n_pebbles": 600,
        "steps": 1000, "dt_s": 1e-7, "wall_s": 1.0, "free_flight_skipped_s": 0.01,
        "column_length_mm": L0_mm, "slab_mm": slab_mm, "stop_reason": "rest",
        "time_first_contact_s": 0.0005,
        "definitions": {"eps1": "synthetic test value"},
    }
    for key in ("eps1", "d0_over_d"):
        if m[key] is None:
            m[f"{key}_note"] = f"synthetic: {key} undefined on purpose"
            m[f"{key}_residual_note"] = f"synthetic: {key}_residual undefined on purpose"
    if not speed["speed_m_s"]:
        m["speed_vs_penetration_note"] = "synthetic: no speed record on purpose"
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
    pos = np.array([[px, py, z] for z in zs for px, py in layer])
    # in-plane jitter (seeded), so that a slice through the axis cuts balls at every depth
    pos[:, :2] += np.random.default_rng(0).uniform(-0.45, 0.45, (pos.shape[0], 2)) * r_ball
    return pos


def _deform(pos0, eps1, d0_over_d, r, fraction=1.0, splash=0, splash_m=0.0):
    """The column shortened by ``fraction`` eps1 and widened at the top to d0 / (d0/d)
    (bulge decaying over two ball diameters below the top); the ``splash`` topmost balls
    thrown radially outwards by ``splash_m``."""
    p = pos0.copy()
    p[:, 2] *= 1 - fraction * eps1
    top = p[:, 2].max()
    bulge = fraction * (1 / d0_over_d - 1) * np.exp(-(top - p[:, 2]) / (2 * r))
    p[:, :2] *= (1 + bulge)[:, None]
    if splash:
        k = np.argsort(-pos0[:, 2])[:splash]
        rho = np.hypot(p[k, 0], p[k, 1])
        phi = np.where(rho > 0, np.arctan2(p[k, 1], p[k, 0]), np.linspace(0, 6.28, splash))
        p[k, 0] += fraction * splash_m * np.cos(phi)
        p[k, 1] += fraction * splash_m * np.sin(phi)
    return p


def write_synthetic_run(path, eps1, d0_over_d, *, length_mm=40.0, radius_mm=6.0,
                        ball_radius_mm=1.0, labels=("initial", "zero_velocity", "final"),
                        n_pebbles=20, n_frames=0, v0_m_s=1.0, impactor_radius_mm=None,
                        impactor_thickness_mm=4.0, splash=0, splash_mm=60.0,
                        rebound=0.8):
    """run.h5 in the impact stage's layout: a lattice column, shortened by eps1 and widened
    at the top to d0 / (d0/d), with an impactor of ``n_pebbles`` above it (body 0).

    ``n_frames`` > 0 adds /frames (the layout of the impact stage: per-frame positions,
    velocities and displacements of every ball, the impactor's face height and velocity):
    the column deforms in proportion to the penetration, the impactor's speed falling from
    v0 to zero at 60 % of the frames, then the column relaxes to ``rebound`` of its
    deformation while the impactor moves back up. ``splash`` topmost balls are thrown
    ``splash_mm`` outwards (beyond most frames)."""
    r = ball_radius_mm * 1e-3
    pos0 = _lattice_column(length_mm * 1e-3, radius_mm * 1e-3, r)
    n = pos0.shape[0]
    top0 = pos0[:, 2].max()
    deformed = _deform(pos0, eps1, d0_over_d, r, 1.0, splash, splash_mm * 1e-3)
    residual = _deform(pos0, eps1, d0_over_d, r, rebound, splash, splash_mm * 1e-3)
    top = deformed[:, 2].max() if not splash else np.sort(deformed[:, 2])[-splash - 1]
    face = top + r
    R = (impactor_radius_mm if impactor_radius_mm is not None else radius_mm) * 1e-3
    peb = np.column_stack([np.linspace(-R + r, R - r, n_pebbles), np.zeros(n_pebbles),
                           np.full(n_pebbles, face + r)])
    states = {"initial": (0, np.vstack([pos0, peb + [0, 0, top0 - top + 0.05]])),
              "first_contact": (5, np.vstack([pos0, peb + [0, 0, top0 - top]])),
              "zero_velocity": (10, np.vstack([deformed, peb])),
              "final": (20, np.vstack([residual, peb + [0, 0, 1e-3]]))}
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
        if n_frames:
            _write_frames(f, n_frames, pos0, eps1, d0_over_d, r, splash, splash_mm * 1e-3,
                          rebound, peb, top0, top, radius, body, v0_m_s, R,
                          impactor_thickness_mm * 1e-3, length_mm * 1e-3)
    return {"n_column": n, "face_zero_velocity_m": bottoms["zero_velocity"], "top_m": top}


def _write_frames(f, n_frames, pos0, eps1, d0_over_d, r, splash, splash_m, rebound, peb,
                  top0, top, radius, body, v0, R, thickness, length0):
    n = pos0.shape[0]
    k_zero = max(1, int(0.6 * (n_frames - 1)))
    x_stop = top0 - top                      # penetration at zero velocity
    # loading: x(s) = x_stop (1 - (1 - s)^2), speed v0 (1 - s) (s = k / k_zero)
    t_stop = 2 * x_stop / v0 if v0 > 0 else 1e-3
    times, xs, vzs, fracs = [], [], [], []
    for k in range(n_frames):
        if k <= k_zero:
            s = k / k_zero
            times.append(s * t_stop)
            xs.append(x_stop * (1 - (1 - s) ** 2))
            vzs.append(-v0 * (1 - s))
            fracs.append(xs[-1] / x_stop if x_stop > 0 else 1.0)
        else:
            s = (k - k_zero) / max(1, n_frames - 1 - k_zero)
            times.append(t_stop * (1 + 2 * s))
            xs.append(x_stop * (1 - (1 - rebound) * s) - 0.2 * v0 * t_stop * s)
            vzs.append(0.1 * v0)
            fracs.append(1 - (1 - rebound) * s)
    g = f.create_group("frames")
    g["time_s"] = np.array(times)
    g["step"] = np.arange(n_frames, dtype=np.int64) * 100
    bottoms = top0 + r - np.array(xs)
    g["impactor_bottom_z_m"] = bottoms
    g["impactor_vz_m_s"] = np.array(vzs)
    g["ball_id"] = np.arange(radius.size, dtype=np.int64)
    g["radius_m"] = radius
    g["body"] = body
    g.attrs["n_column"] = n
    g.attrs["floor_z_m"] = 0.0
    g.attrs["impactor_radius_m"] = R
    g.attrs["impactor_thickness_m"] = thickness
    g.attrs["length0_m"] = length0
    start = np.vstack([pos0, peb + [0, 0, bottoms[0] - (peb[:, 2] - r).min()]])
    prev = start
    for k in range(n_frames):
        col = _deform(pos0, eps1, d0_over_d, r, fracs[k], splash, splash_m * k / n_frames)
        p = np.vstack([col, peb + [0, 0, bottoms[k] - (peb[:, 2] - r).min()]])
        dt = times[k] - times[k - 1] if k else 1.0
        h = g.create_group(f"{k:04d}")
        h.attrs["time_s"] = times[k]
        h.attrs["step"] = 100 * k
        h["pos_m"] = p.astype(np.float32)
        h["vel_m_s"] = ((p - prev) / dt).astype(np.float32)
        h["displacement_m"] = (p - start).astype(np.float32)
        prev = p


def synthetic_compression_test(sigma3_Pa, a_per_Pa=None, b_per_Pa=None, speed_m_s=0.05,
                               max_strain=0.05, n=300):
    """A compression test result (calibration.compression_test's keys) whose deviator
    follows the hyperbola eps/(a + b eps), or, without a and b, a column without strength
    (a small peak at the start, then nothing: no Duncan-Chang fit)."""
    eps = np.linspace(0.0, max_strain, n)
    if a_per_Pa is None:
        q = 2e3 * eps / 1e-3 * np.exp(-eps / 1e-3)
    else:
        q = eps / (a_per_Pa + b_per_Pa * eps)
    return {"sigma3_target_Pa": float(sigma3_Pa), "platen_speed_m_s": speed_m_s,
            "inertial_number": 1e-4, "strain_rate_per_s": speed_m_s / 0.15,
            "n_bonds_start": 0, "n_bonds_end": 0,
            "curve": {"axial_strain": eps.tolist(), "deviator_Pa": q.tolist(),
                      "sigma3_Pa": [float(sigma3_Pa)] * n}}


CALIBRATION = {"sigma3_Pa": [0, 5000, 20000], "theory_sigma3_Pa": 0, "platen_speed_m_s": 0.05,
               "rate_check_speed_factor": 2.0, "rate_check_tolerance": 0.1,
               "max_axial_strain": 0.05, "fit_strain_min": 0.005}


def synthetic_calibration():
    """(tests, rate_tests, result) of a calibration: no fit unconfined (so the nearest
    confined fit stands in), hyperbolas at 5 and 20 kPa, and a rate check unconfined."""
    from soilimpact.analysis.fits import calibrate

    tests = [synthetic_compression_test(0.0), synthetic_compression_test(5e3, 3e-8, 4e-5),
             synthetic_compression_test(2e4, 7e-9, 2.6e-5)]
    rate = [synthetic_compression_test(0.0, speed_m_s=0.1)]
    return tests, rate, calibrate(tests, CALIBRATION, 1800.0, rate)
