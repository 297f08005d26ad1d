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

With dissipation the balance closes to O(dt), not O(dt^2): the dissipated work is booked as
F_d(t_n) . v(t_n - dt/2) dt, half a step behind the impulse's true work
F_d . (v_{n-1/2} + v_{n+1/2})/2 dt. The second test checks that first-order convergence
(halving dt halves the error), which fails if any term is missing or has the wrong sign.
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


def _dissipative_run(rng, rho, emod, params, steps_per_contact, duration_s):
    m = box_of_balls(rng, rho, wall_fric=0.3)
    dt = shortest_contact_time(m, emod) / steps_per_contact
    sim = Simulation(m, params(fric=0.3, dp_nratio=0.2, dp_sratio=0.2, ks_over_kn=0.5),
                     gravity_m_s2=(0.0, 0.0, -1000.0), dt_s=dt, skin_m=2e-4)
    sim.cycle(1)
    e0 = sim.energy.copy()
    sim.cycle(int(duration_s / dt))
    return sim, e0


def test_energy_balance_with_friction_dashpots_gravity_converges_first_order(params, rho,
                                                                           emod):
    """Dashpots, Coulomb slip and gravity all at work: balance_error <= 1.5e-2 at 100 steps
    per contact and it halves (ratio 0.5 +- 0.1) when dt halves."""
    errs = []
    for n in (100, 200):
        sim, e0 = _dissipative_run(np.random.default_rng(7), rho, emod, params, n, 1.45e-2)
        e = sim.energy
        # every mechanism really acted, with the right sign
        assert e[en.E_DASHPOT] > 0.1 * e0[en.E_KINETIC]
        assert e[en.E_SLIP] > 0.01 * e0[en.E_KINETIC]
        assert abs(e[en.E_GRAVITY]) > 0.1 * e0[en.E_KINETIC]
        errs.append(en.balance_error(e, e0))
    assert errs[0] < 1.5e-2
    assert errs[1] / errs[0] == pytest.approx(0.5, abs=0.1)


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
