"""A settled column of balls on a floor: the floor carries the weight (statics).

Closed form: at rest, every ball's contact forces balance its weight, so the floor pushes
up with sum m_i g, i.e. the force of the balls on the floor wall (Model.wforce_N) is
(0, 0, -sum m_i g), and the contact under ball k carries the weight of ball k and all
balls above it. The column (five unequal balls, touching, on the z axis) settles under
gravity with local damping and normal dashpots, driven by Simulation.run until PFC's
average unbalanced-force ratio is below 1e-7.
"""
import numpy as np
import pytest

from soilimpact.dem import Model, Simulation

G = 9.81


def test_settled_column_floor_force_equals_weight(params, rho):
    """|wforce_z| of the floor = sum m g (1e-3), wforce_x,y = 0; each ball-ball contact's
    normal force = weight of the balls above it (1e-3); aratio < 1e-7 reached."""
    radii = np.array([1.2e-3, 0.9e-3, 1.0e-3, 0.8e-3, 1.1e-3])
    z = radii[0] + np.concatenate([[0.0], np.cumsum(radii[:-1] + radii[1:])])
    m = Model()
    m.add_balls(np.stack([np.zeros(5), np.zeros(5), z], axis=1), radii, density_kg_m3=rho)
    floor = m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], fric=0.3)
    sim = Simulation(m, params(fric=0.3, dp_nratio=0.2, dp_sratio=0.2), gravity_m_s2=(0, 0, -G),
                     local_damping=0.7, timestep_safety=0.5, skin_m=1e-4)
    stopped = sim.run(200000, stop=lambda s: s.model.step > 0 and s.unbalanced()[0] < 1e-7,
                      check_every=500)
    assert stopped, "the column did not settle"
    weight = m.mass_kg.sum() * G
    assert -m.wforce_N[floor, 2] == pytest.approx(weight, rel=1e-3)
    assert np.abs(m.wforce_N[floor, :2]).max() < 1e-9 * weight
    # contact between ball k and k + 1 carries the balls k + 1 .. 4
    for i, j, fn in zip(m.pair_i, m.pair_j, m.pair_fn_N):
        if j == i + 1:
            assert fn == pytest.approx(m.mass_kg[j:].sum() * G, rel=1e-3)
    assert np.count_nonzero(m.pair_fn_N) == 4
