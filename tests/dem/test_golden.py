"""A golden run: the state of a small packing after 300 cycles, stored in the tree
(tests/data/golden_packing.npz), reproduced bit for bit by the plain reference loop
(``engine.advance``), the serial fast path and the threaded one (2 threads).

The packing (288 balls on a jittered lattice, a fixed ball, a three-pebble clump, a floor,
a cylinder and a disc impactor driven into the top) has every branch of the law: bonds
(some break in tension and in shear), Coulomb slip, both dashpots in dp_mode 1, the
deformability stiffness, gravity and local damping, contacts that open and close, wall
candidates rebuilt as the disc moves. The first file was written by the engine before
the contact law was moved out of the fast kernels into contact.py, so the test proved
that the move changed no bit.

The file holds the packing's state before the first cycle as well (``start__*``), and the
run starts from it: building the packing calls numpy and BLAS (random numbers, the
clump's inertia tensor, d.T @ d), whose last bits may depend on the CPU: on an AMD Zen 5
the run differed from the first file everywhere at 1e-13 relative, while the engine's
kernels gave the same bits for every code generation (numba's haswell, skylake-avx512 and
znver5 targets), so the difference came from the build. The file was
rewritten that way by the kernels that reproduced the first file on the CPU that wrote it
(a3b7bd9's); ``test_the_packing_builds_to_the_stored_start`` checks the build against the
stored start to rounding. Regenerate it (only on purpose: a change of the physics) with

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


def stored_start_simulation(threads, rr_fric=0.0):
    """golden_simulation's packing, its arrays replaced by the golden file's start (the
    same controls and walls; the kernels' data are redone from the arrays at the first
    cycle)."""
    sim = golden_simulation(threads, rr_fric)
    golden = np.load(GOLDEN)
    m = sim.model
    for name in m.array_fields():
        setattr(m, name, golden[f"start__{name}"].copy())
    m.time_s, m.step = float(golden["start_time_s"]), int(golden["start_step"])
    return sim


def golden_run(threads, reference, rr_fric=0.0, build=False):
    """The packing after the cycles of CALLS: (state arrays by name, energies); from the
    golden file's start, or as built here (build)."""
    sim = (golden_simulation if build else stored_start_simulation)(threads, rr_fric)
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
    start = golden_simulation(1).model
    state, e_ref, _ = golden_run(1, True, build=True)
    _, e_fast, _ = golden_run(1, False, build=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, energy_reference=e_ref, energy_fast=e_fast,
                        start_time_s=start.time_s, start_step=start.step,
                        **{f"start__{k}": getattr(start, k) for k in start.array_fields()},
                        **state)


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


def test_the_packing_builds_to_the_stored_start():
    """The packing built here is the golden file's start, to the rounding of the CPU's
    numpy and BLAS (bit for bit on the CPU that wrote the file)."""
    golden = np.load(GOLDEN)
    m = golden_simulation(1).model
    for name in m.array_fields():
        want = golden[f"start__{name}"]
        got = getattr(m, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        if np.issubdtype(want.dtype, np.floating):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-18, err_msg=name)
        else:
            assert np.array_equal(got, want), name


def test_a_run_from_the_start_as_built_equals_the_run_from_the_stored_start():
    """Starting from the arrays (the file's way) changes no bit against running the
    Simulation as it was built: the kernels' data are redone from the arrays alone."""
    sim = golden_simulation(1)
    m = sim.model
    arrays = {k: getattr(m, k).copy() for k in m.array_fields()}
    for n in CALLS:
        sim.cycle(n)
    again = golden_simulation(1)
    for k, v in arrays.items():
        setattr(again.model, k, v)
    for n in CALLS:
        again.cycle(n)
    for name in STATE:
        assert np.array_equal(getattr(sim.model, name), getattr(again.model, name)), name
    assert np.array_equal(sim.energy, again.energy)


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
