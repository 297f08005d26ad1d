"""HDF5 state files (io.py): a restart continues to the bit; bad files are refused by name.

Run, save, continue; load the file, continue the same number of cycles: positions,
velocities, spins, clump states, walls, contact lists and histories (shear, normal force,
bond flags), the time step and the energy terms must be identical (np.array_equal), with
the automatic time step, Verlet rebuilds, bonds, friction, a clump and a moving wall all in
play. A truncated file and a foreign HDF5 file raise StateFileError naming the file.
"""
import h5py
import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel
from soilimpact.dem.io import StateFileError, load_state, save_state


def small_system(rng, rho, params):
    m = Model()
    g = (np.arange(3) + 0.5) * 2.05e-3
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    m.add_balls(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1),
                rng.uniform(0.99e-3, 1.03e-3, 27), density_kg_m3=rho)
    m.vel_m_s[:] = rng.normal(size=(27, 3)) * 0.2
    peb = np.array([[3.0e-3, 3.0e-3, 8.0e-3], [4.2e-3, 3.0e-3, 8.3e-3]])
    mass, centre, tensor, _ = mass_properties_voxel(peb, [0.9e-3, 0.7e-3], 0.15e-3,
                                                    density_kg_m3=rho)
    b = m.add_clump(peb, [0.9e-3, 0.7e-3], mass, centre, tensor)
    m.bvel_m_s[b] = [0.0, 0.0, -0.5]
    m.bangmom_kg_m2_s[b] = [1e-10, -2e-10, 0.5e-10]
    for k in range(2):
        n = np.zeros(3)
        n[k] = 1.0
        m.add_plane(np.zeros(3), n, fric=0.3)
        m.add_plane(np.full(3, 6.2e-3), -n, fric=0.3)
    m.add_plane(np.zeros(3), [0.0, 0.0, 1.0], fric=0.3, velocity_m_s=(0.0, 0.0, 0.05))
    sim = Simulation(m, params(fric=0.3, ks_over_kn=0.5, dp_nratio=0.2, dp_sratio=0.05,
                               cb_tenf_N=2.0, cb_shearf_N=0.2),
                     gravity_m_s2=(0.0, 0.0, -500.0), timestep_safety=0.5, skin_m=5e-5,
                     steps_per_contact=30.0)
    sim.install_bonds(gap_m=2e-5)
    sim.place_pebbles()
    return sim


def test_restart_from_hdf5_is_bit_identical(tmp_path, rho, params, rng):
    """save -> continue vs load -> continue: every model array, dt and energy identical."""
    sim = small_system(rng, rho, params)
    sim.cycle(3000)
    path = tmp_path / "state.h5"
    save_state(str(path), sim, meta={"seed": 1, "stage": "test", "config": {"a": [1, 2]}},
               extra={"t_s": np.arange(3.0)})
    rebuilds_before = sim.n_rebuilds
    sim.cycle(4000)
    assert sim.n_rebuilds > rebuilds_before, "the continuation must cross neighbour rebuilds"
    assert sim.model.pair_bonded.any() and sim.model.pair_shear_N.any()

    sim2, meta, extra = load_state(str(path))
    assert meta["seed"] == 1 and meta["stage"] == "test" and meta["config"] == {"a": [1, 2]}
    assert np.array_equal(extra["t_s"], np.arange(3.0))
    sim2.cycle(4000)
    a, b = sim.model, sim2.model
    assert a.step == b.step and a.time_s == b.time_s and sim.dt_s == sim2.dt_s
    for name in a.array_fields():
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(sim.energy, sim2.energy)
    assert sim.params == sim2.params
    assert sim2.steps_per_contact == sim.steps_per_contact == 30.0
    assert np.array_equal(sim.gravity, sim2.gravity)


def test_truncated_and_foreign_files_raise_state_file_error(tmp_path, rho, params, rng):
    """A truncated state file, a foreign HDF5 file, a non-HDF5 file and a missing file each
    raise StateFileError whose message names the file."""
    sim = small_system(rng, rho, params)
    good = tmp_path / "good.h5"
    save_state(str(good), sim)
    data = good.read_bytes()
    for frac in (0.5, 0.9):
        bad = tmp_path / f"truncated_{frac}.h5"
        bad.write_bytes(data[: int(frac * len(data))])
        with pytest.raises(StateFileError, match=str(bad)):
            load_state(str(bad))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("pos_m", data=np.zeros((3, 3)))
        f.attrs["format"] = "somebody-else"
    with pytest.raises(StateFileError, match=str(foreign)):
        load_state(str(foreign))
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5 at all\n")
    with pytest.raises(StateFileError, match=str(text)):
        load_state(str(text))
    with pytest.raises(StateFileError, match="missing.h5"):
        load_state(str(tmp_path / "missing.h5"))
    # nothing half-written is left behind by save_state
    assert sorted(p.name for p in tmp_path.iterdir() if ".tmp" in p.name) == []
