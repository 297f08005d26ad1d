"""A golden run: the state of a small packing after 300 cycles, stored in the tree
(tests/data/golden_packing.npz), reproduced bit for bit by the plain reference loop
(``engine.advance``), the serial fast path and the threaded one (2 threads).

The packing (288 balls on a jittered lattice, a fixed ball, a three-pebble clump, a floor,
a cylinder and a disc impactor driven into the top) has every branch of the law: bonds
(some break in tension and in shear), Coulomb slip, both dashpots in dp_mode 1, the
deformability stiffness, gravity and local damping, contacts that open and close, wall
candidates rebuilt as the disc moves. The file was written by the engine before the
contact law was moved out of the fast kernels into contact.py, so the test proves that
the move changed no bit. Regenerate it (only on purpose: a change of the physics) with

    PYTHONPATH=src python tests/dem/test_golden.py

Positions, velocities, spins, forces, torques, |F| sums, the stored contact state (shear
histories, linear normal forces, bond flags) of pairs and walls, the walls' forces and
positions and the clump's state are compared with np.array_equal; the energies too, the
reference's and the fast paths' apart (the fast paths sum them per block of balls).
"""
import sys
from pathlib import Path

import numpy as np

from soilimpact.dem import ContactParams, Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_packing.npz"
CALLS = (120, 100, 80)                  # cycles per call: histories carried across calls
STATE = ("pos_m", "vel_m_s", "angvel_rad_s", "force_N", "torque_N_m", "pair_i", "pair_j",
         "pair_shear_N", "pair_fn_N", "pair_bonded", "wshear_N", "wforce_N", "wpoint_m",
         "bpos_m", "bvel_m_s", "bquat", "bangmom_kg_m2_s")


def golden_simulation(threads, rr_fric=0.0):
    """The packing, its contact parameters and run controls (see the module docstring);
    rr_fric > 0: with rolling resistance (rolling.py)."""
    rng = np.random.default_rng(28)
    m = Model()
    nx, ny, nz = 6, 6, 8
    r0 = 1e-3
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"),
                 -1).reshape(-1, 3)
    pos = (g - (nx - 1) / 2) * 1.995 * r0 * np.array([1.0, 1.0, 0.0])
    pos[:, 2] = r0 + g[:, 2] * 1.995 * r0
    pos += rng.normal(0.0, 5e-6, pos.shape)
    m.add_balls(pos, r0 * rng.uniform(0.995, 1.005, len(pos)), density_kg_m3=2600.0)
    m.vel_m_s[:] = rng.normal(0.0, 0.2, (len(pos), 3))
    m.angvel_rad_s[:] = rng.normal(0.0, 100.0, (len(pos), 3))
    m.fixed[0] = 1
    top = pos[:, 2].max() + 2.0 * r0
    peb = np.array([[0.0, 0.0, top], [1.6e-3, 0.0, top], [0.8e-3, 1.4e-3, top]])
    mass, centre, tensor, _ = mass_properties_voxel(peb, 1e-3, 2e-4, density_kg_m3=2600.0)
    m.add_clump(peb, 1e-3, mass, centre, tensor)
    m.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), fric=0.4)
    m.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 8.04e-3, (0.0, 0.05), fric=0.3)
    m.add_disc((0.0, 0.0, top + 0.99e-3), (0.0, 0.0, -1.0), 4e-3,
               velocity_m_s=(0.0, 0.0, -1.0), fric=0.2)
    p = ContactParams(emod_Pa=1e8, ks_over_kn=0.7, fric=0.35, dp_nratio=0.3, dp_sratio=0.2,
                      dp_mode=1, cb_tenf_N=0.5, cb_shearf_N=0.4, shear_limited=True,
                      rr_fric=rr_fric)
    sim = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -9.81), local_damping=0.05, dt_s=2e-7,
                     skin_m=1e-4, threads=threads)
    sim.rebalance_every = 4             # threaded: re-cuts and serial windows as well
    sim.install_bonds(gap_m=2e-5)
    return sim


def golden_run(threads, reference, rr_fric=0.0):
    """The packing after the cycles of CALLS: (state arrays by name, energies)."""
    sim = golden_simulation(threads, rr_fric)
    for n in CALLS:
        sim.cycle(n, reference=reference)
    m = sim.model
    out = {name: getattr(m, name).copy() for name in STATE}
    out["fmag_N"] = sim.fmag.copy()
    if rr_fric > 0.0:
        out["pair_rmom_N_m"] = m.pair_rmom_N_m.copy()
        out["wrmom_N_m"] = m.wrmom_N_m.copy()
    return out, sim.energy.copy(), sim


def write_golden(path=GOLDEN):
    """Write the golden file from the engine as it is now (reference loop's state; the
    reference's energies and the fast paths' energies)."""
    state, e_ref, _ = golden_run(1, True)
    _, e_fast, _ = golden_run(1, False)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, energy_reference=e_ref, energy_fast=e_fast, **state)


def _check(threads, reference):
    golden = np.load(GOLDEN)
    state, energy, sim = golden_run(threads, reference)
    assert sim.model.pair_bonded.sum() > 0 and (golden["pair_bonded"] == 0).any()
    assert sim.n_wall_rebuilds > 1                    # the disc moved past its reach
    for name, got in state.items():
        want = golden[name]
        assert got.dtype == want.dtype and got.shape == want.shape, name
        assert np.array_equal(got, want), f"{name} differs from the golden run"
    want = golden["energy_reference" if reference else "energy_fast"]
    assert np.array_equal(energy, want)


def test_reference_loop_reproduces_the_golden_run():
    _check(1, True)


def test_serial_fast_path_reproduces_the_golden_run():
    _check(1, False)


def test_threaded_fast_path_reproduces_the_golden_run():
    _check(2, False)


def test_rolling_resistance_keeps_the_bits_on_every_path():
    """The packing with rolling resistance (ball-ball, ball-pebble and ball-wall moments,
    bonded contacts among them): the reference loop, the serial and the threaded fast paths
    give the same bits (compared with each other: no golden file of its own)."""
    ref, _, sim = golden_run(1, True, rr_fric=0.2)
    m = sim.model
    peb = (m.body[m.pair_i] >= 0) | (m.body[m.pair_j] >= 0)
    assert np.count_nonzero(ref["pair_rmom_N_m"].any(axis=1) & peb) > 0
    assert np.count_nonzero(ref["pair_rmom_N_m"].any(axis=1) & (m.pair_bonded > 0)) > 0
    for w in range(m.n_walls):                         # floor, cylinder and disc
        assert ref["wrmom_N_m"][:, w].any(), w
    for threads in (1, 2):
        got, _, _ = golden_run(threads, False, rr_fric=0.2)
        for name, want in ref.items():
            assert np.array_equal(got[name], want), f"{name} differs ({threads} threads)"


if __name__ == "__main__":
    write_golden(Path(sys.argv[1]) if len(sys.argv) > 1 else GOLDEN)
    print(f"wrote {sys.argv[1] if len(sys.argv) > 1 else GOLDEN}")
