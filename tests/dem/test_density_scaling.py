"""Density scaling (dem.integrate.density_scaling, PFC's ``model mechanical timestep
scale``): inertial masses and moments of inertia raised, never lowered, so that no free
ball's critical step is below a quantile of the balls' translational ones; the automatic
step then follows that quantile instead of the smallest ball and the rotational bound.
Its rotational form (dem.integrate.rotational_scaling) raises only the moments of inertia,
so that each ball's rotational step is its translational one, the masses left physical."""
import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.integrate import ball_critical_steps, density_scaling, rotational_scaling
from soilimpact.dem.state import sphere_inertia


def _polydisperse_pile(rng, rho, params):
    """64 balls of radii 0.9 - 1.15 mm on a lattice in a box of six planes, overlapping a
    little (the box holds them together), one fixed, ks = 100 kn."""
    m = Model()
    g = (np.arange(4) + 0.5) * 2.0e-3
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    centres = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    m.add_balls(centres, rng.uniform(0.9e-3, 1.15e-3, len(centres)), density_kg_m3=rho)
    for k in range(3):
        n = np.zeros(3)
        n[k] = 1.0
        m.add_plane(np.zeros(3), n)
        m.add_plane(np.full(3, 8.0e-3), -n)
    m.fixed[0] = 1
    return Simulation(m, params(ks_over_kn=100.0, dp_nratio=0.2, dp_sratio=0.01))


def _steps(sim):
    m, p = sim.model, sim.params
    return ball_critical_steps(m.pair_i, m.pair_j, m.pair_bonded, m.pos_m, m.radius_m,
                               m.mass_kg, m.inertia_kg_m2, m.body, m.fixed, p.emod_Pa,
                               p.ks_over_kn, p.dp_nratio, p.dp_sratio, p.kn_const_N_m,
                               p.ks_const_N_m)


def test_no_ball_steps_below_the_quantile_and_none_gets_lighter(rng, rho, params):
    sim = _polydisperse_pile(rng, rho, params)
    m = sim.model
    mass0, inertia0, dt0 = m.mass_kg.copy(), m.inertia_kg_m2.copy(), sim.dt_s
    dt_t, dt_r = _steps(sim)
    free = m.fixed == 0
    assert np.all(np.isinf(dt_t[~free]))
    target = np.quantile(dt_t[free], 0.5)
    assert dt_r[free].min() < target            # the rotational bound of ks = 100 kn binds
    fm, fi = density_scaling(m, sim.params, 0.5)
    assert np.all(fm >= 1.0) and np.all(fi >= 1.0)
    assert np.array_equal(m.mass_kg, mass0 * fm) and np.array_equal(m.inertia_kg_m2,
                                                                   inertia0 * fi)
    assert np.all(fm[~free] == 1.0)              # a fixed ball is left as it was
    st, sr = _steps(sim)
    assert st[free].min() == pytest.approx(target, rel=1e-12)
    assert sr[free].min() == pytest.approx(target, rel=1e-12)
    # balls whose translational step is above the quantile keep their mass; every ball's
    # rotation (sqrt(0.4 / 100) of its translation here) gets a larger moment of inertia
    above = free & (dt_t > target)
    assert above.any() and np.all(fm[above] == 1.0) and np.all(fi[free] > 1.0)
    sim.update_timestep()
    assert sim.dt_s > 1.5 * dt0


def test_a_scaled_pile_settles_at_its_longer_step(rng, rho, params):
    """Scaled, the boxed pile (no gravity, local damping) runs at its longer automatic step
    without blowing up and relaxes as the unscaled one does: still in contact, its
    unbalanced-force ratio falls below 1e-2 within the same number of cycles."""
    ratios = {}
    for scaled in (False, True):
        sim = _polydisperse_pile(rng, rho, params)
        if scaled:
            density_scaling(sim.model, sim.params, 0.5)
            sim.update_timestep()
        sim.local_damping = 0.7
        sim.cycle(4000)
        assert np.all(np.isfinite(sim.model.pos_m))
        assert sim.contact_count()[0].mean() > 2.0
        ratios[scaled] = sim.unbalanced()[0]
    assert ratios[False] < 1e-2 and ratios[True] < 1e-2, ratios


@pytest.mark.parametrize("ks_over_kn", [100.0, 1.0])
def test_rotational_scaling_gives_each_ball_its_translational_step(rng, rho, params,
                                                                  ks_over_kn):
    """Every free ball's rotational step equals its translational one whatever contacts it
    has (ks / kn is the same on each); masses and fixed balls untouched; applying it twice
    gives the same bits and off gives back the spheres' own inertia."""
    sim = _polydisperse_pile(rng, rho, params)
    sim.params = params(ks_over_kn=ks_over_kn, dp_nratio=0.2, dp_sratio=0.01)
    sim.update_timestep()
    m = sim.model
    mass0, dt0 = m.mass_kg.copy(), sim.dt_s
    free = m.fixed == 0
    n_contacts = sim.contact_count()[0]
    assert n_contacts[free].min() < n_contacts[free].max()   # balls with different contacts
    factor = rotational_scaling(m, sim.params)
    assert np.all(factor[free] > 1.0) and np.all(factor[~free] == 1.0)
    assert np.array_equal(m.mass_kg, mass0)
    st, sr = _steps(sim)
    assert sr[free] == pytest.approx(st[free], rel=1e-12)
    # for a sphere the factor is 2.5 ks fs / (kn fn + ks fs), the same for every ball
    assert factor[free] == pytest.approx(np.full(free.sum(), factor[free][0]), rel=1e-12)
    fn_ = 1.0 / (np.sqrt(1.04) - 0.2) ** 2
    fs_ = 1.0 / (np.sqrt(1.0001) - 0.01) ** 2
    assert factor[free][0] == pytest.approx(2.5 * ks_over_kn * fs_ / (fn_ + ks_over_kn * fs_),
                                            rel=1e-12)
    scaled = m.inertia_kg_m2.copy()
    rotational_scaling(m, sim.params)
    assert np.array_equal(m.inertia_kg_m2, scaled)
    sim.update_timestep()
    if ks_over_kn == 100.0:
        # the step now follows the smallest translational step, not the rotational one
        assert sim.dt_s == pytest.approx(sim.timestep_safety * st[free].min(), rel=1e-12)
        assert sim.dt_s > 1.5 * dt0
    else:
        # ks = kn: rotation hardly binds (factor 1.02), the contact duration does here
        assert sim.dt_s >= dt0
    rotational_scaling(m, sim.params, on=False)
    assert np.array_equal(m.inertia_kg_m2, sphere_inertia(m.mass_kg, m.radius_m))


def test_rotationally_scaled_pile_settles_under_gravity_with_physical_weight(rng, rho, params):
    """A boxed pile settling under gravity at its longer step: the walls carry the pile's
    physical weight at rest, with and without the scaling (the full density scaling would
    have them carry the raised masses), and the scaled one needs fewer cycles for the same
    simulated time."""
    weights = {}
    for scaled in (False, True):
        sim = _polydisperse_pile(np.random.default_rng(3), rho, params)
        m = sim.model
        m.fixed[0] = 0
        sim.gravity[:] = (0.0, 0.0, -9.81)
        if scaled:
            rotational_scaling(m, sim.params)
            sim.update_timestep()
        sim.local_damping = 0.7
        dt = sim.dt_s
        sim.cycle(int(round(0.01 / dt)))
        assert np.all(np.isfinite(m.pos_m))
        # the box's walls carry the pile's weight (the top one pushes down on it too)
        weights[scaled] = (float(m.wforce_N[:, 2].sum()), dt)
    weight = float(m.mass_kg.sum()) * 9.81
    for scaled, (fz, _) in weights.items():
        assert abs(fz) == pytest.approx(weight, rel=0.02), (scaled, fz, weight)
    assert weights[True][1] > 1.4 * weights[False][1]
