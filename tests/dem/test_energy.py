"""Energy: a frictionless, undamped box of bouncing balls conserves it; with friction,
dashpots and gravity the engine's bookkeeping (energy.py) still balances.

Closed form: with no dissipation and no external work, E_kin + E_strain is constant, and
balance_error(e, e0) = |sum(e) - sum(e0)| / max|term| must stay at zero. Leapfrog keeps
velocities at half steps, so *during* a contact E_kin(v_{n+1/2}) + E_strain(x_n) is off by
O(dt) (about 1.6 % at 100 steps per contact; it returns when the contact ends). In free
flight the half-step velocity is the exact one, so the balance is read only at instants when
no contact is active; what is left there is the per-collision error of leapfrog with a force
that switches on at an arbitrary phase of the step, O((w0 dt)^3) and of random sign: it
must not accumulate into a drift. At 1000 steps per contact it is a few 1e-9 per collision, so
1e5 steps with dozens of collisions stay far below 1e-6.

The dashpot work is booked as the impulses' true work F_d . (v_{n-1/2} + v_{n+1/2})/2 dt, to
second order (telescoped over each contact, forces.py), so with dashpots and gravity the
balance closes to O(dt^2): halving dt quarters the error. Booked with v_{n-1/2} alone it
closed to O(dt) only: up to 20 % on one collision and ~4 % in the small collapse below at
the default step, where it now closes within 1 % (0.1 - 0.7 % and 0.7 %). Coulomb slip is
still booked to O(dt) (its shear increment uses the half-step velocity): with friction the
error halves with dt, ~1e-3 at 100 steps per contact. Both convergence tests fail if any
term is missing or has the wrong sign.
"""
import math

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem import energy as en

L_BOX = 5.0e-3
RADII = np.array([1.0e-3, 1.2e-3, 0.8e-3, 1.1e-3])
CENTRES = np.array([[1.3e-3, 1.3e-3, 1.3e-3], [3.7e-3, 1.3e-3, 3.7e-3],
                    [1.3e-3, 3.7e-3, 3.7e-3], [3.7e-3, 3.7e-3, 1.3e-3]])


def box_of_balls(rng, rho, wall_fric=0.0):
    m = Model()
    m.add_balls(CENTRES, RADII, density_kg_m3=rho)
    m.vel_m_s[:] = rng.normal(size=(4, 3))
    m.angvel_rad_s[:] = rng.normal(size=(4, 3)) * 100.0
    for k in range(3):
        n = np.zeros(3)
        n[k] = 1.0
        m.add_plane(np.zeros(3), n, fric=wall_fric)
        m.add_plane(np.full(3, L_BOX), -n, fric=wall_fric)
    return m


def shortest_contact_time(m, emod):
    """t_c of the stiffest normal contact: the smallest ball against a wall."""
    i = int(np.argmin(RADII))
    kn = math.pi * RADII[i] * emod
    return math.pi / math.sqrt(kn / m.mass_kg[i])


def test_frictionless_undamped_box_conserves_energy_over_1e5_steps(params, rho, emod, rng):
    """E_kin + E_strain constant: balance_error < 1e-6 at every free-flight instant over
    1e5 steps (about 1000 steps per contact), with >= 20 collisions; spins unchanged."""
    m = box_of_balls(rng, rho)
    dt = shortest_contact_time(m, emod) / 1000.0
    sim = Simulation(m, params(), dt_s=dt, skin_m=2e-4)
    sim.cycle(1)
    e0 = sim.energy.copy()
    assert e0[en.E_STRAIN] == 0.0
    spin0 = m.angvel_rad_s.copy()
    errors, collisions = [], 0
    v_prev = m.vel_m_s.copy()
    for _ in range(1000):
        sim.cycle(100)
        if sim.energy[en.E_STRAIN] == 0.0:       # no contact at the last force evaluation
            errors.append(en.balance_error(sim.energy, e0))
            collisions += int(np.sum(np.any(m.vel_m_s != v_prev, axis=1)))
            v_prev = m.vel_m_s.copy()
    assert m.step == 100001
    assert collisions >= 20, f"only {collisions} collisions: the test exercises nothing"
    assert len(errors) > 300
    assert max(errors) < 1e-6
    # frictionless: the only torque is the round-off of n x (Fn n)
    np.testing.assert_allclose(m.angvel_rad_s, spin0, rtol=1e-12)
    assert sim.energy[en.E_DASHPOT] == sim.energy[en.E_SLIP] == 0.0


def _dissipative_run(rng, rho, emod, params, steps_per_contact, duration_s, fric=0.3):
    m = box_of_balls(rng, rho, wall_fric=fric)
    dt = shortest_contact_time(m, emod) / steps_per_contact
    sim = Simulation(m, params(fric=fric, dp_nratio=0.2, dp_sratio=0.2, ks_over_kn=0.5),
                     gravity_m_s2=(0.0, 0.0, -1000.0), dt_s=dt, skin_m=2e-4)
    sim.cycle(1)
    e0 = sim.energy.copy()
    sim.cycle(int(duration_s / dt))
    return sim, e0


def test_energy_balance_with_friction_dashpots_gravity_converges_first_order(params, rho,
                                                                           emod):
    """Dashpots, Coulomb slip and gravity all at work: balance_error <= 2e-3 at 100 steps
    per contact and it halves (ratio 0.5 +- 0.1) when dt halves (the slip's booking)."""
    errs = []
    for n in (100, 200):
        sim, e0 = _dissipative_run(np.random.default_rng(7), rho, emod, params, n, 1.45e-2)
        e = sim.energy
        # every mechanism really acted, with the right sign
        assert e[en.E_DASHPOT] > 0.1 * e0[en.E_KINETIC]
        assert e[en.E_SLIP] > 0.01 * e0[en.E_KINETIC]
        assert abs(e[en.E_GRAVITY]) > 0.1 * e0[en.E_KINETIC]
        errs.append(en.balance_error(e, e0))
    assert errs[0] < 2e-3
    assert errs[1] / errs[0] == pytest.approx(0.5, abs=0.1)


def test_energy_balance_with_dashpots_and_gravity_converges_second_order(params, rho, emod):
    """Frictionless, dashpots and gravity: the dashpot work booked to second order, the
    balance_error <= 1e-4 at 100 steps per contact and it quarters (0.25 +- 0.1) when dt
    halves."""
    errs = []
    for n in (100, 200):
        sim, e0 = _dissipative_run(np.random.default_rng(7), rho, emod, params, n, 1.45e-2,
                                   fric=0.0)
        assert sim.energy[en.E_DASHPOT] > 0.1 * e0[en.E_KINETIC]
        assert sim.energy[en.E_SLIP] == 0.0
        errs.append(en.balance_error(sim.energy, e0))
    assert errs[0] < 1e-4
    assert errs[1] / errs[0] == pytest.approx(0.25, abs=0.1)


def _one_collision(params, rho, beta, wall):
    """One oblique collision with spin and friction (0.3) at the automatic step: ball-ball
    (unequal) or a ball on a plane. Returns (sim, e0) once the pieces are apart again."""
    m = Model()
    if wall:
        r = 1.2e-3
        m.add_balls([[0.0, 0.0, r + 2e-5]], [r], density_kg_m3=rho)
        m.vel_m_s[0] = [0.3, 0.1, -0.5]
        m.angvel_rad_s[0] = [50.0, -80.0, 20.0]
        m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], fric=0.3)
    else:
        r1, r2 = 1.0e-3, 1.5e-3
        m.add_balls([[0.0, 0.0, 0.0], [r1 + r2 + 2e-5, 0.8e-3, 0.0]], [r1, r2],
                    density_kg_m3=rho)
        m.vel_m_s[0] = [0.3, 0.0, 0.05]
        m.vel_m_s[1] = [-0.4, 0.0, 0.0]
        m.angvel_rad_s[0] = [0.0, 40.0, 60.0]
    sim = Simulation(m, params(fric=0.3, dp_nratio=beta, dp_sratio=beta), skin_m=1e-4)
    sim.cycle(1)
    e0 = sim.energy.copy()
    for _ in range(1000):
        sim.cycle(10)
        if sim.energy[en.E_DASHPOT] > 0.0 and sim.energy[en.E_STRAIN] == 0.0:
            return sim, e0
    raise AssertionError("the pieces did not separate")


@pytest.mark.parametrize("wall", [False, True], ids=["ball-ball", "ball-wall"])
@pytest.mark.parametrize("beta", [0.05, 0.2, 0.35, 0.6])
def test_one_collision_balances_within_1_percent_at_the_default_step(beta, wall, params, rho):
    """Dashpots (normal and shear), slip and spin on one collision at the default automatic
    step (20 steps per contact): balance_error < 1 % (up to 20 % with the dashpot work
    booked at the half-step velocity), with the dashpots taking >= 10 % of the energy."""
    sim, e0 = _one_collision(params, rho, beta, wall)
    assert sim.energy[en.E_DASHPOT] > 0.1 * e0[en.E_KINETIC]
    assert en.balance_error(sim.energy, e0) < 1e-2


def test_gravity_collapse_balances_within_1_percent_at_the_default_step(params, rho):
    """A column of 54 balls released with gaps in a box collapses under gravity (frictional,
    normal and shear dashpots) at the default automatic step: balance_error < 1 % after
    40000 steps, most of the gravity work dissipated by the dashpots."""
    rng = np.random.default_rng(5)
    r0 = 1e-3
    g = np.stack(np.meshgrid(np.arange(3), np.arange(3), np.arange(6), indexing="ij"),
                 -1).reshape(-1, 3)
    pos = (g - np.array([1, 1, 0])) * 2.4 * r0 + np.array([0.0, 0.0, 1.3 * r0])
    pos[:, :2] += rng.uniform(-0.08 * r0, 0.08 * r0, (len(pos), 2))      # none touching
    m = Model()
    m.add_balls(pos, r0 * rng.uniform(0.9, 1.1, len(pos)), density_kg_m3=rho)
    m.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), fric=0.3)
    for k in range(2):
        for side in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[k] = -side
            m.add_plane(-8e-3 * normal, normal, fric=0.3)
    sim = Simulation(m, params(fric=0.3, dp_nratio=0.3, dp_sratio=0.1, ks_over_kn=0.5),
                     gravity_m_s2=(0.0, 0.0, -9.81), skin_m=2e-4)
    sim.cycle(1)
    e0 = sim.energy.copy()
    sim.cycle(40000)
    e = sim.energy
    assert e[en.E_DASHPOT] > 0.5 * e[en.E_GRAVITY] > 0.0
    assert en.balance_error(e, e0) < 1e-2


def test_free_falling_massive_wall_books_its_gravity_work(params):
    """A free (mass > 0) plane wall falling under g with nothing to hit: its kinetic energy
    comes from gravity, so the balance must hold (to O(g dt / v), ~1e-3 here)."""
    m = Model()
    m.add_balls([[0.0, 0.0, -1.0]], [1e-3], mass_kg=1e-5)      # far below, out of reach
    m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, -1.0], velocity_m_s=(0.0, 0.0, -0.1),
                mass_kg=0.085)
    sim = Simulation(m, params(), gravity_m_s2=(0.0, 0.0, -9.81), dt_s=1e-5)
    sim.cycle(1)
    e0 = sim.energy.copy()
    sim.cycle(2000)
    assert m.wvel_m_s[0, 2] == pytest.approx(-0.1 - 9.81 * 2001e-5, rel=1e-9)
    assert en.balance_error(sim.energy, e0) < 1e-3
