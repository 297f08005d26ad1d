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
