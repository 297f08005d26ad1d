"""Coulomb friction against a plane wall: a sliding block and a sliding-then-rolling sphere.

Block: a body that cannot roll, sliding on a floor with friction mu under gravity g, feels
F = -mu m g, so v(t) = v0 - mu g t and it stops at t_stop = v0 / (mu g), then stays.
A single sphere rolls, so the "block" is a flat clump: three pebbles in a triangle resting
on the floor. Friction below the centre of mass pitches it forward; the triangle's base
carries that moment by shifting normal load between pebbles, their sum stays m g, so the
deceleration is still mu g (once the start-up rocking, damped by the normal dashpots, has
died out).

Sphere (solid, I = 2/5 m r^2) launched with v0 and no spin: friction decelerates it at mu g
and spins it up at mu m g r / I = 5/2 mu g / r until the contact point stops slipping,
v = w r, at t_roll = 2 v0 / (7 mu g); from then on it rolls at v = 5/7 v0, w = v / r, with
no friction force. This checks the sign and lever arm of the contact torque.

The wall's friction (add_plane(fric=...)) governs; ContactParams.fric (ball-ball) is set to
a different value so that using the wrong one is caught. No shear dashpot (it would add a
viscous drag during slip in dp_mode 0).
"""
import math

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel

G = 9.81
MU_WALL = 0.4
MU_BALLS = 0.1       # must not be used against the wall


def _record(sim, n_total, every, getter):
    t, v = [], []
    for _ in range(n_total // every):
        sim.cycle(every)
        t.append(sim.model.time_s)
        v.append(getter())
    return np.array(t), np.array(v)


def _settle(sim, steps):
    """Let the body come to rest on the floor under gravity (dashpots damp the bounce)."""
    sim.cycle(steps)


def test_flat_clump_slides_with_deceleration_mu_g_and_stops_at_v0_over_mu_g(params, rho,
                                                                            emod):
    """Flat 3-pebble clump: dv/dt = -mu g (1 %) while sliding, stop at v0/(mu g) (1 %),
    then at rest; no roll."""
    r = 1.0e-3
    side = 1.6 * r                               # overlapping pebbles: one rigid body
    centres = np.array([[0.0, 0.0, r], [side, 0.0, r], [0.5 * side, side * math.sqrt(0.75), r]])
    mass, centre, tensor, _ = mass_properties_voxel(centres, r, r / 12, density_kg_m3=rho)
    m = Model()
    b = m.add_clump(centres, r, mass, centre, tensor)
    m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], fric=MU_WALL)
    kn = math.pi * r * emod
    dt = 0.05 * math.sqrt(mass / (3 * kn))
    sim = Simulation(m, params(fric=MU_BALLS, dp_nratio=0.7), gravity_m_s2=(0.0, 0.0, -G),
                     dt_s=dt)
    _settle(sim, int(2e-3 / dt))
    assert abs(m.bvel_m_s[b, 2]) < 1e-6
    v0 = 0.05
    m.bvel_m_s[b] = [v0, 0.0, 0.0]
    sim.place_pebbles()
    t0 = m.time_s
    t_stop = v0 / (MU_WALL * G)
    t, v = _record(sim, int(1.3 * t_stop / dt), 20, lambda: m.bvel_m_s[b, 0])
    t -= t0
    sliding = (t > 0.2 * t_stop) & (t < 0.8 * t_stop)
    slope = np.polyfit(t[sliding], v[sliding], 1)[0]
    assert slope == pytest.approx(-MU_WALL * G, rel=1e-2)
    stop = t[np.argmax(v <= 0.0)]
    assert v.min() <= 0.0, "never stopped"
    assert stop == pytest.approx(t_stop, rel=1e-2)
    after = t > 1.05 * t_stop
    assert np.all(np.abs(v[after]) < 1e-2 * v0), "friction must hold it, not push it back"
    # it slid, it did not roll: the spin stays tiny (rolling would need w ~ v0 / r)
    w = m.bangmom_kg_m2_s[b] / m.binertia_kg_m2[b].min()
    assert np.linalg.norm(w) < 1e-3 * v0 / r
    assert m.bpos_m[b, 0] - centre[0] == pytest.approx(0.5 * v0 * t_stop, rel=2e-2)


def test_sphere_slides_then_rolls_at_five_sevenths_v0(params, rho, emod):
    """Solid sphere, v0 and no spin: dv/dt = -mu g until t_roll = 2 v0/(7 mu g) (1 %), then
    rolls at v = 5/7 v0 (1e-3) with w r = v (pure rolling, spin about +y for motion +x)."""
    r = 1.0e-3
    m = Model()
    m.add_balls([[0.0, 0.0, r]], [r], density_kg_m3=rho)
    m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], fric=MU_WALL)
    kn = math.pi * r * emod
    dt = 0.05 * math.sqrt(m.mass_kg[0] / kn)
    sim = Simulation(m, params(fric=MU_BALLS, dp_nratio=0.7), gravity_m_s2=(0.0, 0.0, -G),
                     dt_s=dt)
    _settle(sim, int(1e-3 / dt))
    assert abs(m.vel_m_s[0, 2]) < 1e-6
    v0 = 0.1
    m.vel_m_s[0] = [v0, 0.0, 0.0]
    m.angvel_rad_s[0] = 0.0
    t0 = m.time_s
    t_roll = 2.0 * v0 / (7.0 * MU_WALL * G)
    t, v = _record(sim, int(2.0 * t_roll / dt), 10,
                   lambda: (m.vel_m_s[0, 0], m.angvel_rad_s[0, 1]))
    t -= t0
    vx, wy = v[:, 0], v[:, 1]
    sliding = (t > 0.1 * t_roll) & (t < 0.9 * t_roll)
    assert np.polyfit(t[sliding], vx[sliding], 1)[0] == pytest.approx(-MU_WALL * G, rel=1e-2)
    assert np.polyfit(t[sliding], wy[sliding], 1)[0] == pytest.approx(
        2.5 * MU_WALL * G / r, rel=1e-2)
    slip = vx - wy * r                           # contact-point slip speed
    rolled = t[np.argmax(slip <= 1e-3 * v0)]
    assert rolled == pytest.approx(t_roll, rel=1e-2)
    late = t > 1.3 * t_roll
    assert vx[late] == pytest.approx(5.0 / 7.0 * v0, rel=1e-3)
    assert wy[late] * r == pytest.approx(5.0 / 7.0 * v0, rel=1e-3)
