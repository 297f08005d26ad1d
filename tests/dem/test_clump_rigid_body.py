"""Rigid clumps: voxel mass properties and torque-free rotation in closed form.

Mass properties (clump.mass_properties_voxel, PFC's "calculate"): the union of spheres
cut into voxels of side h; the error is a surface effect, O(h / r).
- one sphere: V = 4/3 pi r^3, I = 2/5 m r^2 about every axis through its centre;
- two touching equal spheres (centres 2r apart): V = 2 V1, I_axis = 2 (2/5 m1 r^2),
  I_perp = 2 (2/5 m1 r^2 + m1 r^2);
- two overlapping equal spheres (distance d < 2r): union V = 2 V1 - V_lens,
  V_lens = pi (4r + d)(2r - d)^2 / 12 (the overlap is counted once).

Torque-free motion (Euler's equations): the space-frame angular momentum L is constant
(exactly: the integrator adds only torque to it), the kinetic energy L.w/2 is constant
(to the O(dt^2) error of the midpoint rotation update), and for a symmetric top
(I1 = I2 = A, I3 = C) the symmetry axis e3 precesses about L, de3/dt = (L / A) x e3: at the
rate |L| / A, counter-clockwise about L, at a fixed angle to it.
"""
import math

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import bodies_kinetic_energy, mass_properties_voxel, quat_rotate


def kinetic(m):
    return bodies_kinetic_energy(m.bvel_m_s, m.bquat, m.bangmom_kg_m2_s, m.bmass_kg,
                                 m.binertia_kg_m2)


@pytest.mark.parametrize("h_over_r", [1 / 20, 1 / 40])
def test_voxel_mass_properties_of_a_sphere(rho, h_over_r):
    """One sphere: V = 4/3 pi r^3 (to h/r), centre at its centre (h/10), I = 2/5 m r^2
    on every axis (to 2 h/r), off-diagonal terms ~ 0."""
    r = 1e-3
    c = np.array([[0.3e-3, -0.2e-3, 0.1e-3]])
    mass, centre, tensor, vol = mass_properties_voxel(c, r, h_over_r * r, density_kg_m3=rho)
    v_exact = 4.0 / 3.0 * math.pi * r ** 3
    assert vol == pytest.approx(v_exact, rel=h_over_r)
    assert mass == pytest.approx(rho * vol, rel=1e-12)
    np.testing.assert_allclose(centre, c[0], atol=0.1 * h_over_r * r)
    np.testing.assert_allclose(np.diag(tensor), 0.4 * mass * r * r, rtol=2 * h_over_r)
    off = tensor - np.diag(np.diag(tensor))
    assert np.abs(off).max() < 1e-3 * 0.4 * mass * r * r


def test_voxel_mass_properties_of_touching_and_overlapping_pairs(rho):
    """Touching pair: V = 2 V1, I_axis = 4/5 m1 r^2, I_perp = 14/5 m1 r^2 (3e-3).
    Overlapping pair (d = r): V = 2 V1 - pi (4r+d)(2r-d)^2/12 (3e-3), mass given -> kept."""
    r, h = 1e-3, 1e-3 / 30
    v1 = 4.0 / 3.0 * math.pi * r ** 3
    m1 = rho * v1
    c = np.array([[-r, 0.0, 0.0], [r, 0.0, 0.0]])
    mass, centre, tensor, vol = mass_properties_voxel(c, r, h, density_kg_m3=rho)
    assert vol == pytest.approx(2 * v1, rel=3e-3)
    np.testing.assert_allclose(centre, 0.0, atol=0.05 * h)
    assert tensor[0, 0] == pytest.approx(2 * 0.4 * m1 * r * r, rel=3e-3)
    assert tensor[1, 1] == pytest.approx(2 * (0.4 * m1 * r * r + m1 * r * r), rel=3e-3)
    assert tensor[2, 2] == pytest.approx(tensor[1, 1], rel=1e-3)
    d = r
    c = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, d]])
    mass, centre, tensor, vol = mass_properties_voxel(c, r, h, mass_kg=1e-5)
    lens = math.pi * (4 * r + d) * (2 * r - d) ** 2 / 12.0
    assert vol == pytest.approx(2 * v1 - lens, rel=3e-3)
    assert mass == 1e-5
    assert centre[2] == pytest.approx(0.5 * d, abs=0.05 * h)


def asymmetric_clump(rho):
    """Four pebbles of different sizes: three distinct principal moments."""
    peb = np.array([[0.0, 0.0, 0.0], [1.6e-3, 0.0, 0.0], [0.0, 1.0e-3, 0.3e-3],
                    [0.2e-3, 0.1e-3, 0.9e-3]])
    rad = np.array([1.0e-3, 0.8e-3, 0.6e-3, 0.5e-3])
    mass, centre, tensor, _ = mass_properties_voxel(peb, rad, 0.05e-3, density_kg_m3=rho)
    return peb, rad, mass, centre, tensor


def test_torque_free_asymmetric_clump_keeps_L_exactly_and_energy(params, rho):
    """4 unequal pebbles, I1 < I2 < I3: L (space frame) bit-identical after 1e5 steps,
    E_rot constant to 1e-6 (w dt = 0.01, ~160 turns); pebble velocities = d(pos)/dt."""
    peb, rad, mass, centre, tensor = asymmetric_clump(rho)
    moments = np.linalg.eigvalsh(tensor)
    assert moments[1] - moments[0] > 0.1 * moments[0]
    assert moments[2] - moments[1] > 0.05 * moments[1]
    m = Model()
    b = m.add_clump(peb, rad, mass, centre, tensor)
    L0 = np.array([0.3, 1.0, -0.5]) * moments.mean() * 1000.0
    m.bangmom_kg_m2_s[b] = L0
    m.bvel_m_s[b] = [0.01, -0.02, 0.005]
    dt = 0.01 / (np.linalg.norm(L0) / moments[0])
    sim = Simulation(m, params(), dt_s=dt)
    sim.place_pebbles()
    e0 = kinetic(m)
    worst = 0.0
    for _ in range(100):
        sim.cycle(1000)
        worst = max(worst, abs(kinetic(m) / e0 - 1.0))
    assert np.array_equal(m.bangmom_kg_m2_s[b], L0)
    assert worst < 1e-6
    assert np.linalg.norm(m.bquat[b]) == pytest.approx(1.0, abs=1e-12)
    # the pebbles ride on the body: their velocity is the central difference of positions
    x0 = m.pos_m.copy()
    sim.cycle(1)
    v_mid = m.vel_m_s.copy()
    sim.cycle(1)
    np.testing.assert_allclose((m.pos_m - x0) / (2 * dt), v_mid, rtol=0,
                               atol=1e-4 * np.abs(v_mid).max())
    # the clump's centre moves at constant velocity
    assert m.bpos_m[b] == pytest.approx(centre + m.bvel_m_s[b] * m.time_s, rel=1e-9)


def test_symmetric_top_precesses_at_L_over_A(params):
    """I = diag(A, A, C), C = 2A: the symmetry axis turns about L at |L|/A (1e-4),
    counter-clockwise about L, at a constant angle to L."""
    A, C, mass = 2e-11, 4e-11, 2e-5
    peb = np.array([[0.0, 0.0, -0.5e-3], [0.0, 0.0, 0.5e-3]])
    m = Model()
    b = m.add_clump(peb, 0.8e-3, mass, np.zeros(3), np.diag([A, A, C]))
    axis_body = np.eye(3)[int(np.argmax(m.binertia_kg_m2[b]))]
    L = np.array([0.2, -0.4, 1.0]) * 1e-8
    m.bangmom_kg_m2_s[b] = L
    rate = np.linalg.norm(L) / A
    dt = 0.005 / rate
    sim = Simulation(m, params(), dt_s=dt)
    sim.place_pebbles()
    Lh = L / np.linalg.norm(L)
    u = np.cross(Lh, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(Lh, u)

    def e3():
        q = m.bquat[b]
        return np.array(quat_rotate(q[0], q[1], q[2], q[3], *axis_body))

    t, phi, tilt = [], [], []
    for _ in range(400):                         # about 3 turns
        sim.cycle(10)
        a = e3()
        t.append(m.time_s)
        phi.append(math.atan2(a @ v, a @ u))
        tilt.append(a @ Lh)
    phi = np.unwrap(phi)
    slope = np.polyfit(t, phi, 1)[0]
    assert slope == pytest.approx(rate, rel=1e-4)
    assert np.ptp(tilt) < 1e-6


def test_clump_on_a_floor_gets_a_finite_automatic_time_step(params, rho, emod):
    """Regression (integrate.stiffness_timestep counted no wall contact for clumps, so a
    clump alone on a floor got dt = inf): dt <= safety sqrt(M / kn_wall), and with it the
    clump settles on the floor under gravity (overlap M g / (3 kn) per pebble, 1e-2)."""
    r = 1.0e-3
    centres = np.array([[0.0, 0.0, r], [1.6 * r, 0.0, r], [0.8 * r, 1.6 * r * 0.75 ** 0.5, r]])
    radii = np.full(3, r)
    mass, centre, tensor, _ = mass_properties_voxel(centres, radii, r / 12, density_kg_m3=rho)
    m = Model()
    b = m.add_clump(centres, radii, mass, centre, tensor)
    m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], fric=0.3)
    sim = Simulation(m, params(fric=0.3, dp_nratio=0.7), gravity_m_s2=(0.0, 0.0, -9.81),
                     timestep_safety=0.5)
    kn = math.pi * r * emod
    assert np.isfinite(sim.dt_s) and 0.0 < sim.dt_s <= 0.5 * math.sqrt(mass / kn)
    sim.cycle(int(2e-3 / sim.dt_s))
    assert abs(m.bvel_m_s[b, 2]) < 1e-6
    sink = centre[2] - m.bpos_m[b, 2]
    assert sink == pytest.approx(mass * 9.81 / (3 * kn), rel=1e-2)


def _spinning_slab_on_a_bed(params, rho, threads):
    """A slab of 4 x 4 x 3 pebbles (the top ones never in reach of a ball) coming down
    at 2 m/s, spinning, onto a bed of 36 balls on a floor: as the impactor of the study."""
    rng = np.random.default_rng(5)
    m = Model()
    g = (np.arange(6) - 2.5) * 2.05e-3
    X, Y = np.meshgrid(g, g, indexing="ij")
    bed = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 1.0e-3)], axis=1)
    m.add_balls(bed + rng.normal(0.0, 2e-5, bed.shape), np.full(len(bed), 1.0e-3),
                density_kg_m3=rho)
    m.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), fric=0.3)
    h = (np.arange(4) - 1.5) * 1.8e-3
    A, B, C = np.meshgrid(h, h, np.arange(3) * 1.8e-3, indexing="ij")
    peb = np.stack([A.ravel(), B.ravel(), 3.3e-3 + C.ravel()], axis=1)
    mass, centre, tensor, _ = mass_properties_voxel(peb, 1e-3, 2e-4, density_kg_m3=rho)
    b = m.add_clump(peb, 1e-3, mass, centre, tensor)
    m.bvel_m_s[b] = (0.05, 0.0, -2.0)
    m.bangmom_kg_m2_s[b] = 40.0 * np.diag(tensor) * (0.3, -0.2, 1.0)
    sim = Simulation(m, params(ks_over_kn=0.5, fric=0.3, dp_nratio=0.2, dp_sratio=0.1),
                     gravity_m_s2=(0.0, 0.0, -9.81), dt_s=2e-7, skin_m=1e-4, threads=threads)
    sim.place_pebbles()
    sim.rebuild()
    return sim


def test_pebbles_out_of_reach_placed_late_keep_the_bits(params, rho):
    """The fast kernels place a clump's pebbles out of reach of any contact only when they
    could have moved half a skin, and all of them at a call's end: the serial and threaded
    paths give the reference loop's bits (which places every pebble every cycle), through
    rebuilds, while pebbles are out of reach and while the slab hits the bed."""
    runs = []
    for threads, reference in ((1, True), (1, False), (2, False)):
        sim = _spinning_slab_on_a_bed(params, rho, threads)
        out_of_reach = []
        for n in (150, 400, 350, 600, 500):
            sim.cycle(n, reference=reference)
            if not reference:
                out_of_reach.append(sim._k["pinact"].size)
        m = sim.model
        runs.append((sim, {k: getattr(m, k).copy() for k in
                           ("pos_m", "vel_m_s", "angvel_rad_s", "force_N", "torque_N_m",
                            "bpos_m", "bvel_m_s", "bquat", "bangmom_kg_m2_s",
                            "pair_shear_N", "pair_fn_N")}, out_of_reach))
    ref_sim, ref, _ = runs[0]
    assert ref_sim.n_rebuilds > 3
    assert np.abs(ref_sim.model.force_N[:36]).sum() > 0.0      # the slab met the bed
    for _sim, got, out_of_reach in runs[1:]:
        # all 48 out of reach in flight (the rebuilds then come from the late placement),
        # the top two layers once the slab is on the bed
        assert max(out_of_reach) == 48 and min(out_of_reach) <= 32
        for k, want in ref.items():
            assert np.array_equal(got[k], want), k
