"""Blow-up guard: an overlap beyond max_overlap_fraction of the smaller radius stops the run
with a BlowUpError naming the step and the balls (by their stable ball_id, not the array
index), and the model's clock stands at that step.
"""
import re

import numpy as np
import pytest

from soilimpact.dem import BlowUpError, Model, Simulation


def model_with_renumbered_balls(rho):
    """Six balls, two removed: ids [0, 2, 3, 5] at indices [0, 1, 2, 3]."""
    m = Model()
    m.add_balls([[k * 1e-2, 0.0, 0.0] for k in range(6)], np.full(6, 1e-3), density_kg_m3=rho)
    m.remove_balls(np.array([1, 0, 1, 1, 0, 1], bool))
    assert list(m.ball_id) == [0, 2, 3, 5]
    return m


def test_initial_overlap_raises_blowup_naming_step_and_ball_ids(params, rho):
    """Indices 1 and 2 (ids 2 and 3) overlap by 60 % of a radius: BlowUpError at step 0
    names ids 2 and 3."""
    m = model_with_renumbered_balls(rho)
    m.pos_m[2] = m.pos_m[1] + [1.4e-3, 0.0, 0.0]         # overlap 0.6 r > 0.5 r
    m.invalidate_contacts()
    sim = Simulation(m, params())
    with pytest.raises(BlowUpError) as info:
        sim.cycle(10)
    msg = str(info.value)
    assert "step 0" in msg
    assert re.search(r"ball ids \[2, 3\]", msg), msg
    assert m.step == 0


def test_overlap_growing_during_the_run_names_the_step_it_happened(params, rho):
    """Soft contact (E* = 1e3 Pa), head-on at 1 m/s: the overlap passes 0.5 r mid-run,
    ~510 steps in; the message names ids 3 and 5 and the step, which is model.step and
    the exact count of clean cycles: a replay runs that many and blows up on the next."""
    def make():
        m = model_with_renumbered_balls(rho)
        m.pos_m[3] = m.pos_m[2] + [2.0e-3 + 1e-5, 0.0, 0.0]   # ids 3 and 5, a 10 um gap
        m.vel_m_s[3] = [-1.0, 0.0, 0.0]
        m.invalidate_contacts()
        return m, Simulation(m, params(emod_Pa=1e3), dt_s=1e-6, skin_m=2e-4)

    m, sim = make()
    with pytest.raises(BlowUpError) as info:
        sim.run(100000, check_every=1000)          # the blow-up falls inside a chunk
    msg = str(info.value)
    step = int(re.search(r"step (\d+)", msg).group(1))
    # gap 10 um + 0.5 mm of overlap at ~1 m/s (barely slowed by so soft a spring)
    assert 505 <= step <= 520
    assert step == m.step
    assert re.search(r"ball ids \[3, 5\]", msg), msg
    assert 2e-3 - np.linalg.norm(m.pos_m[3] - m.pos_m[2]) > 0.5e-3
    m2, sim2 = make()
    sim2.cycle(step)                               # clean
    with pytest.raises(BlowUpError, match=f"step {step},"):
        sim2.cycle(1)


def test_ball_pushed_through_a_wall_names_the_wall(params, rho):
    """A ball driven into a plane: the message names the ball id and the wall index."""
    m = model_with_renumbered_balls(rho)
    m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    m.add_plane([0.0, 0.0, -1.0], [0.0, 0.0, 1.0])
    m.pos_m[:, 2] = 2e-3
    m.pos_m[1, 2] = 0.4e-3                               # id 2, 0.6 r into wall 0
    sim = Simulation(m, params())
    with pytest.raises(BlowUpError, match=r"step 0.*ball ids \[2\] and wall 0"):
        sim.cycle(1)


def model_with_a_pair_across_the_threads(rho, gap_m, speed_m_s):
    """300 balls on a lattice 4 mm apart (three blocks of contact_lists.BALL_BLOCK, so two
    threads get two ranges); ball 299 next to ball 0, which moves towards it: the pair
    (0, 299) straddles every cut of the ranges (a cross pair, computed by the thread of
    ball 299)."""
    n = 300
    g = np.arange(n)
    pos = np.stack([g % 10, (g // 10) % 10, g // 100], axis=1) * 4e-3
    m = Model()
    m.add_balls(pos.astype(float), np.full(n, 1e-3), density_kg_m3=rho)
    m.pos_m[299] = m.pos_m[0] + [2e-3 + gap_m, 0.0, 0.0]
    m.vel_m_s[0] = [speed_m_s, 0.0, 0.0]
    m.invalidate_contacts()
    return m


@pytest.mark.parametrize("threads", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_overlap_of_a_pair_across_the_threads_names_the_same_step_and_balls(params, rho,
                                                                           threads):
    """The blow-up of a pair whose balls two threads own is found in the threads' window
    (parallel.ensure_group), not by a serial pass: at step 0 for an initial overlap, and at
    the same step as on one thread for a growing one, naming ids 0 and 299."""
    m = model_with_a_pair_across_the_threads(rho, -1.2e-3, 0.0)   # overlap 0.6 r
    sim = Simulation(m, params(), threads=threads)
    with pytest.raises(BlowUpError, match=r"step 0\b.*ball ids \[0, 299\]"):
        sim.cycle(10)
    assert m.step == 0

    steps = []
    for t in (1, threads):
        m = model_with_a_pair_across_the_threads(rho, 1e-5, 1.0)
        sim = Simulation(m, params(emod_Pa=1e3), dt_s=1e-6, skin_m=2e-4, threads=t)
        sim.rebalance_every = 0                         # every cycle on the threads
        with pytest.raises(BlowUpError, match=r"ball ids \[0, 299\]") as info:
            sim.cycle(2000)
        steps.append(int(re.search(r"step (\d+)", str(info.value)).group(1)))
        assert steps[-1] == m.step
    assert 505 <= steps[0] <= 520 and steps[1] == steps[0]
