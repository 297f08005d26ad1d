"""Synthetic bonded columns for the impact and measure tests (and the free-flight check).

They mimic what the packing stage hands over in ``{outdir}/packing/column.h5``: axis along z
through x = y = 0, floor plane at z = 0 (wall 0, normal +z), the mould cylinder (wall 1)
deactivated, balls touching the floor fixed, bonds installed, gravity zero, at rest, and
meta attributes ``column_top_m``, ``d0_m`` and ``config`` (JSON).

* ``lattice_column``: balls of one radius on a simple cubic lattice, every neighbour pair
  exactly touching and bonded: built at rest, no settling (instant; for unit tests).
* ``settled_column``: radii uniform in [r_min, 1.3 r_min] on a jittered lattice in a mould,
  settled under gravity with local damping, then bonded, released, fixed and rested like
  the packing stage (tens of seconds; for the free-flight comparison on a reduced column).
"""
import json
import math

import numpy as np

from soilimpact.dem import ContactParams, Model, Simulation
from soilimpact.dem.io import save_state

MATERIAL = {  # paper Table 3 in PFC semantics, as in config/config.yaml
    "emod_Pa": 1.0e8, "kratio": 0.01, "kratio_definition": "kn_over_ks", "fric": 0.02,
    "wall_fric": 0.0, "dp_nratio": 0.2, "dp_sratio": 0.01, "dp_mode": 0, "cb_tenf_N": 0.01,
    "cb_shearf_N": 0.0, "cb_shearf_zero_means": "no_strength", "bond_gap_mm": 0.0,
}
DEM = {"timestep_safety": 0.8, "steps_per_contact": 20.0, "verlet_skin_mm": 0.2,
       "checkpoint_interval_steps": 200000, "progress_interval_s": 10.0,
       "max_overlap_fraction": 0.5}


def _finish(model, sim, path, cfg, bulk_density):
    """Common hand-over: bonds, mould off, floor balls fixed, gravity off, velocities 0."""
    sim.install_bonds(1e-12)
    model.remove_wall(1)
    on_floor = model.pos_m[:, 2] - model.radius_m <= 1e-3 * model.radius_m.mean()
    model.fixed[on_floor] = 1
    model.vel_m_s[:] = 0.0
    model.angvel_rad_s[:] = 0.0
    sim.rebuild()
    sim.gravity[:] = 0.0
    sim.local_damping = 0.0
    top = float((model.pos_m[:, 2] + model.radius_m).max())
    rho = np.hypot(model.pos_m[:, 0], model.pos_m[:, 1]) + model.radius_m
    meta = {"stage": "packing", "config": cfg, "seed": int(cfg.get("seed", 0)),
            "code_version": "synthetic", "column_top_m": top, "d0_m": float(2 * rho.max())}
    if path is not None:
        save_state(str(path), sim, meta=meta)
    return sim, meta


def lattice_column(path=None, radius_m=1e-3, column_radius_m=5e-3, n_layers=8,
                   material=None, bulk_density_kg_m3=1800.0):
    """Simple cubic lattice of touching balls (spacing 2r) inside ``column_radius_m``."""
    r = radius_m
    n = int(column_radius_m / (2 * r)) + 1
    g = np.arange(-n, n + 1) * 2 * r
    X, Y = np.meshgrid(g, g, indexing="ij")
    keep = np.hypot(X, Y) + r <= column_radius_m + 1e-12
    xy = np.stack([X[keep], Y[keep]], axis=1)
    pos = np.concatenate([np.column_stack([xy, np.full(len(xy), r + 2 * r * k)])
                          for k in range(n_layers)])
    height = 2 * r * n_layers
    mass_col = bulk_density_kg_m3 * math.pi * column_radius_m ** 2 * height
    return _mould_column(path, pos, r, column_radius_m, height, mass_col, material, 0,
                         bulk_density_kg_m3, "synthetic lattice")


def _mould_column(path, pos, r, column_radius_m, height_m, mass_kg, material, seed,
                  bulk_density_kg_m3, source):
    """Balls of radius r at pos in a floor and mould, their grain density giving the column
    mass mass_kg; the Simulation of the material's law, finished as a column file."""
    radii = np.full(len(pos), r)
    grain = mass_kg / np.sum(4 / 3 * np.pi * radii ** 3)
    model = Model()
    model.add_plane((0, 0, 0), (0, 0, 1))
    model.add_cylinder((0, 0, 0), (0, 0, 1), column_radius_m, (-1.0, 1.0))
    model.add_balls(pos, radii, density_kg_m3=grain)
    mat = dict(MATERIAL if material is None else material)
    sim = Simulation(model, ContactParams.from_config(_si(mat)), timestep_safety=0.8,
                     skin_m=2e-4)
    cfg = {"seed": int(seed), "material": mat, "dem": DEM,
           "column": {"length_mm": height_m * 1e3, "radius_mm": column_radius_m * 1e3,
                      "n_balls": int(len(pos)), "bulk_density_kg_m3": bulk_density_kg_m3,
                      "source": source}}
    return _finish(model, sim, path, cfg, bulk_density_kg_m3)


def gas_column(path=None, radius_m=1e-3, column_radius_m=5e-3, height_m=0.02,
               solid_fraction=0.2, seed=3, material=None, bulk_density_kg_m3=1800.0):
    """A column without any strength: balls of one radius at random, none touching (no
    contacts, no bonds), at rest in the mould's place with the mould removed. An impactor
    only hands momentum to the grains it meets (theory.speed_thrown_aside / _snowplow)."""
    rng = np.random.default_rng(seed)
    r = radius_m
    n = int(solid_fraction * math.pi * column_radius_m ** 2 * height_m / (4 / 3 * math.pi * r ** 3))
    pos = []
    while len(pos) < n:
        rho = (column_radius_m - r) * math.sqrt(rng.uniform())
        phi = rng.uniform(0, 2 * math.pi)
        p = np.array([rho * math.cos(phi), rho * math.sin(phi),
                      rng.uniform(1.05 * r, height_m - r)])
        if not pos or np.min(np.linalg.norm(np.array(pos) - p, axis=1)) > 2.05 * r:
            pos.append(p)
    pos = np.array(pos)
    top = float((pos[:, 2] + r).max())
    mass_col = bulk_density_kg_m3 * math.pi * column_radius_m ** 2 * top
    return _mould_column(path, pos, r, column_radius_m, top, mass_col, material, seed,
                         bulk_density_kg_m3, "synthetic gas")


def settled_column(path=None, n_balls=505, column_radius_m=6e-3, r_min_m=0.95e-3,
                   ratio=1.3, seed=1, material=None, bulk_density_kg_m3=1800.0,
                   settle_steps=400000, aratio=1e-3, rest_steps=5000, gravity_m_s2=9.81,
                   settle_gravity_m_s2=50.0, settle_damping=0.3,
                   progress=None):
    """Polydisperse balls placed at random (random sequential addition) in a mould, settled
    under gravity with local damping, then bonded, released, fixed and rested like the packing
    stage. The settling uses ks = kn (not the study's ks = 100 kn) so that its time step is
    7x longer; bonding and the rest use the study's law. Grain density: column mass / grain
    volume, the column mass being bulk density x mould cross-section x settled height."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(r_min_m, ratio * r_min_m, n_balls)
    # random sequential addition: non-overlapping, uniformly random in a growing slab
    pos = np.zeros((n_balls, 3))
    z_hi = 4 * ratio * r_min_m
    for q in range(n_balls):
        r = radii[q]
        for attempt in range(10000):
            rho = (column_radius_m - r) * math.sqrt(rng.uniform())
            phi = rng.uniform(0, 2 * math.pi)
            p = np.array([rho * math.cos(phi), rho * math.sin(phi), rng.uniform(r, z_hi)])
            if q == 0 or np.all(np.linalg.norm(pos[:q] - p, axis=1) > radii[:q] + r):
                break
            if attempt % 50 == 49:
                z_hi += 0.2 * r_min_m
        pos[q] = p
    mat = dict(MATERIAL if material is None else material)
    model = Model()
    model.add_plane((0, 0, 0), (0, 0, 1), fric=mat["wall_fric"])
    model.add_cylinder((0, 0, 0), (0, 0, 1), column_radius_m, (-1.0, 1.0), fric=mat["wall_fric"])
    model.add_balls(pos, radii, density_kg_m3=2900.0)   # rescaled after settling
    study = ContactParams.from_config(_si(mat))
    quick = ContactParams(emod_Pa=study.emod_Pa, ks_over_kn=1.0, fric=study.fric,
                          dp_nratio=study.dp_nratio, dp_sratio=study.dp_sratio)
    sim = Simulation(model, quick, gravity_m_s2=(0, 0, -settle_gravity_m_s2),
                     local_damping=settle_damping, timestep_safety=0.8, skin_m=2e-4)
    sim.run(settle_steps // 2, stop=lambda s_: s_.model.step > 5000 and s_.unbalanced()[0] < aratio,
            check_every=1000, progress=progress, label="synthetic settling (fast)")
    sim.gravity[:] = (0, 0, -gravity_m_s2)
    sim.local_damping = 0.7
    sim.run(settle_steps // 2, stop=lambda s_: s_.unbalanced()[0] < aratio,
            check_every=1000, progress=progress, label="synthetic settling")
    height = float((model.pos_m[:, 2] + model.radius_m).max())
    mass_col = bulk_density_kg_m3 * math.pi * column_radius_m ** 2 * height
    grain = mass_col / np.sum(4 / 3 * np.pi * radii ** 3)
    model.mass_kg[:] = grain * 4 / 3 * np.pi * radii ** 3
    model.inertia_kg_m2[:] = 0.4 * model.mass_kg * radii ** 2
    sim = Simulation(model, study, gravity_m_s2=(0, 0, -gravity_m_s2), local_damping=0.7,
                     timestep_safety=0.8, skin_m=2e-4)
    sim.cycle(2000)                                   # re-equilibrate with the study law
    cfg = {"seed": int(seed), "material": mat, "dem": DEM,
           "column": {"length_mm": height * 1e3, "radius_mm": column_radius_m * 1e3,
                      "n_balls": int(n_balls), "bulk_density_kg_m3": bulk_density_kg_m3,
                      "source": "synthetic settled"}}
    sim.install_bonds(1e-12)
    model.remove_wall(1)
    on_floor = model.pos_m[:, 2] - model.radius_m <= 1e-3 * model.radius_m.mean()
    model.fixed[on_floor] = 1
    model.vel_m_s[on_floor] = 0.0
    model.angvel_rad_s[on_floor] = 0.0
    sim.rebuild()
    sim.gravity[:] = 0.0
    sim.cycle(rest_steps)
    model.vel_m_s[:] = 0.0
    model.angvel_rad_s[:] = 0.0
    sim.local_damping = 0.0
    top = float((model.pos_m[:, 2] + model.radius_m).max())
    rho = np.hypot(model.pos_m[:, 0], model.pos_m[:, 1]) + model.radius_m
    meta = {"stage": "packing", "config": cfg, "seed": int(seed), "code_version": "synthetic",
            "column_top_m": top, "d0_m": float(2 * rho.max()),
            "porosity": float(1 - np.sum(4 / 3 * np.pi * radii ** 3)
                              / (math.pi * column_radius_m ** 2 * top))}
    if path is not None:
        save_state(str(path), sim, meta=meta)
    return sim, meta


def _si(mat):
    from soilimpact.stages.config import si
    return si(mat)


if __name__ == "__main__":           # quick look: python tests/synthetic_column.py
    import time
    t = time.perf_counter()
    sim, meta = lattice_column()
    print("lattice", sim.model.n_balls, "balls, dt", sim.dt_s, json.dumps(meta["column_top_m"]),
          f"{time.perf_counter() - t:.1f} s")
