"""Measurements of docs/study.md §4 (soilimpact.analysis.measure) on hand-made states with
known answers."""
import math

import numpy as np
import pytest

from soilimpact.analysis import measure

R = 1e-3                  # ball radius of the hand-made lattices
S = 2 * R * (1 - 1e-6)    # lattice spacing: neighbours overlap by 2 nm (robustly "touching")


def lattice(n_layers=8, reach=5e-3):
    """Simple cubic lattice, one ball radius, within ``reach`` of the axis: the outer
    diameter is exactly 2 * reach (balls at rho = 2 S ~ 4 mm reach 5 mm)."""
    g = np.arange(-3, 4) * S
    X, Y = np.meshgrid(g, g, indexing="ij")
    keep = np.hypot(X, Y) + R <= reach * (1 + 1e-9)
    xy = np.stack([X[keep], Y[keep]], axis=1)
    pos = np.concatenate([np.column_stack([xy, np.full(len(xy), R + k * S)])
                          for k in range(n_layers)])
    return pos, np.full(len(pos), R), np.full(len(pos), 1e-5)


def neighbour_bonds(pos):
    i, j = measure.contact_pairs(pos, np.full(len(pos), R), 0.0)
    return i, j


def test_lattice_column_diameter_and_length():
    pos, r, m = lattice()
    d_outer = 2 * (2 * S + R)            # the balls on the axes (rho = 2 S) reach 2 S + R
    st = measure.measure_state(pos, r, m)
    assert st["main_fraction"] == 1.0
    assert st["n_splashed"] == 0 and st["splashed_mass_fraction"] == 0.0
    assert st["end"]["method"] == "main_cluster"
    assert st["end"]["d_m"] == pytest.approx(d_outer, rel=1e-12)
    assert st["length_m"] == pytest.approx(2 * R + 7 * S, rel=1e-12)
    assert st["slab_m"] == pytest.approx(4 * R)
    # top slab (4 mm below the top): the two top layers, each of 13 balls
    assert st["end"]["n_balls"] == 2 * 13


def test_axial_strain_definition():
    assert measure.axial_strain(0.15, 0.12) == pytest.approx(0.2)
    assert measure.axial_strain(0.15, None) is None
    assert measure.ratio(10.0, 12.5) == pytest.approx(0.8)
    assert measure.ratio(10.0, None) is None


def test_expanded_top_slab_gives_larger_d():
    pos, r, m = lattice()
    bonds = neighbour_bonds(pos)                  # bonded: connected whatever the gap
    d0 = measure.measure_state(pos, r, m, bonds=bonds)["end"]["d_m"]
    top_layer = pos[:, 2] > pos[:, 2].max() - 0.5 * R
    pos2 = pos.copy()
    pos2[top_layer, :2] *= 1.5                    # rho 2 S -> 3 S on the axes
    st = measure.measure_state(pos2, r, m, bonds=bonds)
    assert st["main_fraction"] == 1.0
    assert st["end"]["d_m"] == pytest.approx(2 * (3 * S + R), rel=1e-12)
    assert measure.ratio(d0, st["end"]["d_m"]) == pytest.approx((2 * S + R) / (3 * S + R))
    # the same expansion without bonds detaches the moved balls (gaps open): they are no
    # longer part of the main cluster, and d falls back to the lattice's own diameter
    st_free = measure.measure_state(pos2, r, m)
    assert st_free["n_splashed"] == int(top_layer.sum()) - 1   # the axis ball stays put
    assert st_free["end"]["d_m"] == pytest.approx(2 * (2 * S + R), rel=1e-12)


def test_shifted_top_slab_measured_from_the_axis():
    pos, r, m = lattice()
    bonds = neighbour_bonds(pos)
    top2 = pos[:, 2] > pos[:, 2].max() - 2.5 * R  # two top layers, inside the slab
    pos2 = pos.copy()
    pos2[top2, 0] += 0.5e-3
    st = measure.measure_state(pos2, r, m, bonds=bonds)
    assert st["end"]["d_m"] == pytest.approx(2 * (2 * S + 0.5e-3 + R), rel=1e-12)


def test_mushroom_profile_slabs():
    pos, r, m = lattice(n_layers=8)
    bonds = neighbour_bonds(pos)
    top_layer = pos[:, 2] > pos[:, 2].max() - 0.5 * R
    pos[top_layer, :2] *= 1.5
    st = measure.measure_state(pos, r, m, bonds=bonds)
    z, d = st["profile"]
    top = 2 * R + 7 * S
    assert len(z) == math.ceil(top / (4 * R) - 1e-9) == 4
    assert z == sorted(z)
    assert z[-1] == pytest.approx(top - 2 * R)          # centre of the top slab
    assert d[-1] == pytest.approx(st["end"]["d_m"])     # top slab = the end diameter
    assert d[-1] == pytest.approx(2 * (3 * S + R))
    for dk in d[:-1]:
        assert dk == pytest.approx(2 * (2 * S + R))
    # an empty slab is None, not 0
    z2, d2 = measure.mushroom_profile(pos, r, pos[:, 2] > 5e-3, 4 * R, top)
    assert d2[0] is None and d2[-1] is not None


def test_detached_ball_is_splashed():
    pos, r, m = lattice()
    pos = np.vstack([pos, [[0.0, 0.0, pos[:, 2].max() + 10 * R]]])
    r = np.append(r, R)
    m = np.append(m, 2e-5)                        # a heavier grain: mass fraction, not count
    st = measure.measure_state(pos, r, m)
    assert st["n_splashed"] == 1
    assert st["splashed_mass_fraction"] == pytest.approx(2e-5 / m.sum())
    assert st["main_fraction"] == pytest.approx((len(r) - 1) / len(r))
    # the column top is that of the main cluster, not of the flying ball
    assert st["top_m"] == pytest.approx(2 * R + 7 * S)
    assert st["splash_note"] is None


def test_broken_column_gives_none_with_note():
    pos, r, m = lattice(n_layers=9)
    layer = np.round((pos[:, 2] - R) / S).astype(int)
    pos[:, 2] += (layer // 3) * 1e-3             # three blocks of 3 layers, 1 mm apart
    st = measure.measure_state(pos, r, m)
    assert st["main_fraction"] == pytest.approx(1 / 3)
    assert st["length_m"] is None and "broke up" in st["length_note"]
    assert st["end"]["d_m"] is None and "not defined" in st["end"]["note"]
    assert st["splash_note"] is not None
    # with the impactor face known, d is taken over the balls at the impacted end
    face = float((pos[:, 2] + r).max())
    st2 = measure.measure_state(pos, r, m, impactor_face_z=face, impactor_radius_m=8e-3)
    assert st2["end"]["method"] == "impacted_end"
    assert st2["end"]["d_m"] == pytest.approx(2 * (2 * S + R))
    assert "impacted end" in st2["end"]["note"]
    # ... and if no ball is there, d is undefined again, with the reason
    st3 = measure.measure_state(pos, r, m, impactor_face_z=face + 20e-3, impactor_radius_m=8e-3)
    assert st3["end"]["d_m"] is None and "no ball" in st3["end"]["note"]


def test_detached_end_uses_impacted_end():
    pos, r, m = lattice(n_layers=8)
    top2 = pos[:, 2] > pos[:, 2].max() - 2.5 * R
    pos[top2, 2] += 1e-3                          # the top two layers lifted off (25 %)
    pos[top2 & (pos[:, 2] == pos[:, 2].max()), :2] *= 1.5   # and the top one spread
    face = float((pos[:, 2] + r).max())
    st = measure.measure_state(pos, r, m, impactor_face_z=face, impactor_radius_m=8e-3)
    assert st["main_fraction"] == pytest.approx(0.75)
    assert st["end"]["method"] == "impacted_end"
    assert "does not reach the impactor" in st["end"]["note"]
    assert st["end"]["d_m"] == pytest.approx(2 * (3 * S + R))


def test_contact_pairs_match_brute_force():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 0.01, (300, 3))
    r = rng.uniform(0.4e-3, 0.6e-3, 300)
    for gap in (0.0, 2e-4):
        i, j = measure.contact_pairs(pos, r, gap)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) - r[:, None] - r[None]
        bi, bj = np.nonzero(np.triu(d <= gap, 1))
        assert sorted(zip(i.tolist(), j.tolist())) == sorted(zip(bi.tolist(), bj.tolist()))


def test_cluster_labels_sizes_and_ties():
    labels, sizes = measure.cluster_labels(7, [0, 1, 3, 5], [1, 2, 4, 6])
    assert sizes.tolist() == [3, 2, 2]
    assert labels[0] == labels[1] == labels[2] == 0
    assert labels[3] == labels[4] == 1            # tie of sizes: lowest index first
    assert labels[5] == labels[6] == 2


def test_contact_events_and_impulse():
    t = np.arange(10) * 1e-4
    c = np.array([0, 0, 1, 1, 0, 1, 1, 0, 0, 0], bool)
    ev = measure.contact_events(t, c)
    assert ev["first_contact_s"] == pytest.approx(2e-4)
    assert ev["separation_s"] == pytest.approx(7e-4)
    assert ev["duration_s"] == pytest.approx(5e-4)
    assert ev["n_contact_periods"] == 2 and ev["note"] is None
    ev2 = measure.contact_events(t, np.r_[c[:-1], True])
    assert ev2["duration_s"] is None and "still in contact" in ev2["note"]
    assert measure.contact_events(t, np.zeros(10, bool))["first_contact_s"] is None
    assert measure.impulse(t, np.full(10, 3.0)) == pytest.approx(3.0 * 9e-4)


def test_speed_vs_penetration():
    h = np.linspace(0.15, 0.14, 11)
    vz = -np.linspace(2.0, 0.0, 11)
    pen, spd = measure.speed_vs_penetration(0.15, h, vz, max_points=6)
    assert pen[0] == pytest.approx(0.0) and pen[-1] == pytest.approx(0.01)
    assert spd[0] == pytest.approx(2.0) and spd[-1] == pytest.approx(0.0)
    assert len(pen) <= 6


def test_energy_balance_error():
    e0 = np.zeros(9)
    e0[0] = 1.0
    e1 = np.zeros(9)
    e1[0], e1[2] = 0.4, 0.59                      # 1 % of the energy unaccounted for
    assert measure.energy_balance_error(e1, e0) == pytest.approx(0.01)


def test_contact_tolerance_joins_a_released_column():
    """Once gravity is off the contacts of a column at rest open by well under a micron:
    the default tolerance (1 % of a mean diameter) still sees one column; gap 0 does not."""
    g = np.arange(-2, 3) * (2 * R + 0.5e-6)           # every neighbour 0.5 um apart
    X, Y, Z = np.meshgrid(g, g, g + 3 * R, indexing="ij")
    pos = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    r = np.full(len(pos), R)
    m = np.full(len(pos), 1e-5)
    st = measure.measure_state(pos, r, m)
    assert st["contact_gap_m"] == pytest.approx(0.01 * 2 * R)
    assert st["main_fraction"] == 1.0 and st["n_splashed"] == 0
    strict = measure.measure_state(pos, r, m, contact_gap_m=0.0)
    assert strict["n_splashed"] == len(pos) - 1 and strict["length_m"] is None
    # a ball 0.1 mm (5 % of a diameter) off the column is splashed at the default tolerance
    pos2 = np.vstack([pos, [[0.0, 0.0, pos[:, 2].max() + 2 * R + 1e-4]]])
    st2 = measure.measure_state(pos2, np.append(r, R), np.append(m, 1e-5))
    assert st2["n_splashed"] == 1
