"""Normal impact of a linear spring-dashpot contact: restitution and duration in closed form.

A contact of stiffness kn and dashpot c = 2 beta sqrt(m_c kn) (PFC's dp_nratio = beta) is a
damped oscillator for the overlap x: m_c x'' + c x' + kn x = 0, x(0) = 0, x'(0) = v_in.
Its solution x = v_in/w_d exp(-beta w0 t) sin(w_d t), w0 = sqrt(kn/m_c), w_d = w0 sqrt(1-beta^2),
returns to x = 0 after

    t_c = pi / (w0 sqrt(1 - beta^2))        with outgoing speed   e v_in,
    e   = exp(-pi beta / sqrt(1 - beta^2)).

The closed form takes the contact to end when the *overlap* returns to zero, with the full
dashpot acting throughout, so the total force -c x' + kn x is tensile for the last part of
the contact (it is -c v_out < 0 at the exit). That is PFC's dp_mode 0, the engine's default
(dp_mode 1 would cut the tension and give a larger e and shorter duration).

Stiffness from PFC's deformability method: ball-ball kn = pi min(r1, r2)^2 E* / (r1 + r2) with
m_c = m1 m2 / (m1 + m2); ball-wall kn = pi r E* with m_c = m (the wall is rigid).

Both the restitution and the duration are read from free flight only (velocities after the
contact; the exit time by extrapolating the outgoing straight line back to zero gap), so the
measurement itself adds no error. The step is t_c / 3000: the force jumps from -c v_out to 0
at the exit, an O(2 beta w0 dt) ~ 1e-3 error for beta = 0.5, well inside the 1 % tolerance.
"""
import math

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation

BETAS = [0.0, 0.05, 0.2, 0.5]
STEPS_PER_CONTACT = 3000


def closed_form(kn, mc, beta):
    w0 = math.sqrt(kn / mc)
    t_c = math.pi / (w0 * math.sqrt(1.0 - beta * beta))
    e = math.exp(-math.pi * beta / math.sqrt(1.0 - beta * beta))
    return e, t_c


@pytest.mark.parametrize("beta", BETAS)
def test_ball_ball_restitution_and_contact_duration(beta, params, rho, emod):
    """Two unequal balls, head-on: e = exp(-pi b/sqrt(1-b^2)), t_c = pi/(w0 sqrt(1-b^2)),
    w0 = sqrt(kn/m_c), kn = pi min(r)^2 E*/(r1+r2), m_c = m1 m2/(m1+m2); both to 1 %."""
    r1, r2 = 1.0e-3, 1.5e-3                      # unequal: min(r) and m_c both matter
    gap0, v_in = 1.0e-5, 0.5
    m = Model()
    m.add_balls([[0.0, 0.0, 0.0], [r1 + r2 + gap0, 0.0, 0.0]], [r1, r2], density_kg_m3=rho)
    m.vel_m_s[0] = [0.4 * v_in, 0.0, 0.0]       # asymmetric split: only v_rel matters
    m.vel_m_s[1] = [-0.6 * v_in, 0.0, 0.0]
    m1, m2 = m.mass_kg
    kn = math.pi * min(r1, r2) ** 2 * emod / (r1 + r2)
    e, t_c = closed_form(kn, m1 * m2 / (m1 + m2), beta)
    dt = t_c / STEPS_PER_CONTACT
    sim = Simulation(m, params(dp_nratio=beta, dp_sratio=beta), dt_s=dt, skin_m=1e-4)
    t_in = gap0 / v_in                           # first touch
    sim.cycle(int((t_in + 1.3 * t_c) / dt))
    v_out = m.vel_m_s[1, 0] - m.vel_m_s[0, 0]   # separating: > 0
    gap = m.pos_m[1, 0] - m.pos_m[0, 0] - r1 - r2
    assert gap > 0 and v_out > 0, "the balls are still in contact or did not rebound"
    t_out = m.time_s - gap / v_out               # extrapolated back to zero gap
    assert v_out / v_in == pytest.approx(e, rel=1e-2)
    assert (t_out - t_in) == pytest.approx(t_c, rel=1e-2)
    # momentum along the line of centres is exchanged, not created
    p = m1 * m.vel_m_s[0, 0] + m2 * m.vel_m_s[1, 0]
    assert p == pytest.approx(m1 * 0.4 * v_in - m2 * 0.6 * v_in, rel=1e-12, abs=1e-18)


@pytest.mark.parametrize("beta", BETAS)
def test_ball_wall_restitution_and_contact_duration(beta, params, rho, emod):
    """A ball dropped (no gravity) on a plane: same closed forms with kn = pi r E*, m_c = m."""
    r, gap0, v_in = 1.2e-3, 1.0e-5, 0.5
    m = Model()
    m.add_balls([[0.0, 0.0, r + gap0]], [r], density_kg_m3=rho)
    m.vel_m_s[0] = [0.0, 0.0, -v_in]
    m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    kn = math.pi * r * emod
    e, t_c = closed_form(kn, m.mass_kg[0], beta)
    dt = t_c / STEPS_PER_CONTACT
    sim = Simulation(m, params(dp_nratio=beta, dp_sratio=beta), dt_s=dt, skin_m=1e-4)
    t_in = gap0 / v_in
    sim.cycle(int((t_in + 1.3 * t_c) / dt))
    v_out = m.vel_m_s[0, 2]
    gap = m.pos_m[0, 2] - r
    assert gap > 0 and v_out > 0, "the ball is still in contact or did not rebound"
    t_out = m.time_s - gap / v_out
    assert v_out / v_in == pytest.approx(e, rel=1e-2)
    assert (t_out - t_in) == pytest.approx(t_c, rel=1e-2)
    # a normal impact leaves the ball without spin or tangential motion
    assert np.all(m.angvel_rad_s == 0.0) and np.all(m.vel_m_s[0, :2] == 0.0)
