"""Linear and angular momentum of an isolated, dense, colliding assembly are conserved.

Closed form: with no walls, no gravity and no fixed balls, every contact force acts on the
two pieces with opposite signs at one common contact point c = x_i + a_i n = x_j - a_j n
(a_i + a_j = |x_j - x_i|), and the contact torques are (c - x) x F. Hence
sum F = 0 and sum (x x F + tau) = 0 exactly, whatever the friction, dashpots or bonds. The
leapfrog update then conserves, to round-off,

    P = sum m v_{n+1/2}                       (balls and clumps),
    L = sum m x_{n+1} x v_{n+1/2} + I w_{n+1/2}  (orbital + spin; clumps: M X x V + L_body),

because x_{n+1} x v_{n+1/2} - x_n x v_{n-1/2} = x_n x (F_n / m) dt (and
x_{n+1} - x_n || v_{n+1/2}). The assembly: a block of 64 balls
with slight random overlaps, jostled, and 4 clumps thrown at it, with friction, shear and
normal dashpots and bonds on, so that every force path (ball-ball, ball-pebble, bonded,
sliding) acts.
"""
import numpy as np

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel


def dense_cluster(rng, rho, n_side=4, spacing=2.0e-3):
    """A cubic block of n_side^3 balls, radii spread so that about half the lattice
    neighbours overlap slightly (up to 0.3 % of a radius), jostled by random velocities and
    spins, plus four 3-pebble clumps thrown at it from the sides."""
    m = Model()
    g = (np.arange(n_side) - 0.5 * (n_side - 1)) * spacing
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    centres = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    radii = 0.5 * spacing * rng.uniform(0.999, 1.003, centres.shape[0])
    m.add_balls(centres, radii, density_kg_m3=rho)
    half = 0.5 * n_side * spacing
    for k in range(4):                      # clumps thrown at the four side faces
        d = np.array([np.cos(k * np.pi / 2), np.sin(k * np.pi / 2), 0.0])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        base = (half + 2.6e-3) * d + rng.uniform(-1e-3, 1e-3, 3) * [1, 1, 1]
        peb = base + np.outer([-1.0, 0.0, 1.0], 1.0e-3 * axis)
        prad = np.array([0.9e-3, 1.1e-3, 0.7e-3])
        mass, centre, tensor, _ = mass_properties_voxel(peb, prad, 0.15e-3, density_kg_m3=rho)
        b = m.add_clump(peb, prad, mass, centre, tensor)
        m.bvel_m_s[b] = -0.5 * d
        m.bangmom_kg_m2_s[b] = rng.normal(size=3) * 1e-9
    free = m.body < 0
    m.vel_m_s[free] = rng.normal(size=(free.sum(), 3)) * 0.1
    m.angvel_rad_s[free] = rng.normal(size=(free.sum(), 3)) * 100.0
    return m


def momenta(m):
    free = m.body < 0
    mv = m.mass_kg[free, None] * m.vel_m_s[free]
    MV = m.bmass_kg[:, None] * m.bvel_m_s
    p = mv.sum(axis=0) + MV.sum(axis=0)
    p_scale = np.linalg.norm(mv, axis=1).sum() + np.linalg.norm(MV, axis=1).sum()
    orbit = np.cross(m.pos_m[free], mv)
    spin = m.inertia_kg_m2[free, None] * m.angvel_rad_s[free]
    borbit = np.cross(m.bpos_m, MV)
    L = orbit.sum(axis=0) + spin.sum(axis=0) + borbit.sum(axis=0) + m.bangmom_kg_m2_s.sum(axis=0)
    L_scale = sum(np.linalg.norm(a, axis=1).sum() for a in (orbit, spin, borbit,
                                                             m.bangmom_kg_m2_s))
    return p, p_scale, L, L_scale


def test_dense_assembly_conserves_linear_and_angular_momentum(params, rho, rng):
    """|P - P0| <= 1e-12 sum|p_i| and |L - L0| <= 1e-12 sum|l_i| over 4000 steps of a
    colliding cluster with friction, dashpots and bonds (no walls, gravity, fixed balls)."""
    m = dense_cluster(rng, rho)
    sim = Simulation(m, params(fric=0.3, dp_nratio=0.2, dp_sratio=0.1, ks_over_kn=0.5,
                               cb_tenf_N=10.0, cb_shearf_N=5.0), timestep_safety=0.5,
                     skin_m=2e-4)
    assert sim.install_bonds(gap_m=0.0) > 20
    sim.place_pebbles()
    bvel0 = m.bvel_m_s.copy()
    p0, ps0, L0, Ls0 = momenta(m)
    worst_p = worst_L = 0.0
    for _ in range(20):
        sim.cycle(200)
        p, ps, L, Ls = momenta(m)
        worst_p = max(worst_p, np.linalg.norm(p - p0) / max(ps, ps0))
        worst_L = max(worst_L, np.linalg.norm(L - L0) / max(Ls, Ls0))
    assert worst_p < 1e-12
    assert worst_L < 1e-12
    # and the test exercised what it claims to
    _, n_contacts = sim.contact_count()
    assert n_contacts > 60, "the assembly must be dense"
    assert sim.energy[2] > 0.0 and sim.energy[3] > 0.0   # dashpots and slip really acted
    hit = np.linalg.norm(m.bvel_m_s - bvel0, axis=1) > 0.1
    assert hit.sum() >= 2, "the clumps must really collide with the block"
