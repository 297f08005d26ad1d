"""Contact counts (engine.active_contacts, Simulation.contact_count, Impactor.n_contacts)
against their definition, pair by pair: a contact is active when the two balls overlap
(|x_j - x_i| < r_i + r_j) or, where bonds count, when it is bonded; a ball's count is the
number of its active contacts; restricted to a clump, only pairs of one of its pebbles with
a ball of another body count."""
import numpy as np

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel
from soilimpact.dem.engine import active_contacts


def test_contact_counts_follow_their_definition(params, rho, rng):
    m = Model()
    m.add_balls(rng.uniform(0.0, 8e-3, (250, 3)), rng.uniform(0.8e-3, 1.2e-3, 250),
                density_kg_m3=rho)
    peb = np.array([4e-3, 4e-3, 4e-3]) + rng.normal(scale=1.5e-3, size=(12, 3))
    prad = np.full(12, 1.5e-3)
    mass, c, tensor, _ = mass_properties_voxel(peb, prad, 0.3e-3, density_kg_m3=rho)
    clump = m.add_clump(peb, prad, mass, c, tensor)
    sim = Simulation(m, params(), dt_s=1e-8, max_overlap_fraction=10.0)
    pi, pj = m.pair_i, m.pair_j
    d = np.linalg.norm(m.pos_m[pj] - m.pos_m[pi], axis=1)
    overlap = d < m.radius_m[pi] + m.radius_m[pj]
    # bond some pairs that are apart: they count with bonds, not without
    m.pair_bonded[:] = (~overlap & (rng.random(pi.size) < 0.3)).astype(np.uint8)
    active = overlap | (m.pair_bonded > 0)
    assert overlap.sum() > 20 and (active & ~overlap).sum() > 20
    per_ball, total = sim.contact_count()
    expected = np.bincount(pi[active], minlength=m.n_balls) + \
        np.bincount(pj[active], minlength=m.n_balls)
    assert total == active.sum() and np.array_equal(per_ball, expected)
    # one clump's contacts with other bodies, bonds not counted
    mine = (m.body[pi] == clump) != (m.body[pj] == clump)
    n = active_contacts(pi, pj, m.pos_m, m.radius_m, m.pair_bonded, False, m.body, clump,
                        np.zeros(0, np.int64))
    assert n == np.sum(mine & overlap) > 3
    assert np.sum(mine & active) > n                  # bonds would have changed it
