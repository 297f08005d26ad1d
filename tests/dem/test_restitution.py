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

The second half runs at the automatic step (``Simulation``'s dt, bounded by t_c /
steps_per_contact over the neighbour-list pairs): that the bound holds before the contact
forms, and what it gives, for contacts beginning anywhere in a step.
"""
import math

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation

BETAS = [0.0, 0.05, 0.2, 0.5]
STEPS_PER_CONTACT = 3000
E_STAR = 1e8        # conftest's emod, for the set-up helpers below (no fixture there)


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


# ---- at the automatic step (Simulation's own dt: stiffness bound and contact duration)
# The leapfrog contact is first order in dt for the dashpot: its force switches on and off
# at step boundaries (an impulse of up to c v dt at an arbitrary phase of the step) and acts
# with the half-step velocity. At the default 20 steps per contact duration the worst
# restitution error over the entry phase is ~ +1.4 % (beta 0.05), +-3.6 % (0.2), -11 % (0.35)
# and -34 % (0.6), the duration's -0.5 to -3 %; both halve with dt. So 1 % at every phase
# takes these factors (config: dem.steps_per_contact); the study's own step (ks = 100 kn,
# the rotational bound) gives 60 - 130 steps per contact.
STEPS_FOR_1PC = {0.05: 40.0, 0.2: 100.0, 0.35: 400.0, 0.6: 1000.0}
PHASES = (0.1, 0.3, 0.5, 0.7, 0.9)      # where in a step the contact begins


def _ball_ball(params, rho, beta, steps_per_contact, phase, gap0=None):
    """Two unequal balls approaching head-on, apart by gap0 (default: 5 + phase steps of
    travel at the automatic step); returns (sim, v_in, t_in, e, t_c)."""
    r1, r2, v_in = 1.0e-3, 1.5e-3, 0.5

    def build(gap):
        m = Model()
        m.add_balls([[0.0, 0.0, 0.0], [r1 + r2 + gap, 0.0, 0.0]], [r1, r2], density_kg_m3=rho)
        m.vel_m_s[0] = [0.4 * v_in, 0.0, 0.0]
        m.vel_m_s[1] = [-0.6 * v_in, 0.0, 0.0]
        return Simulation(m, params(dp_nratio=beta, dp_sratio=beta), skin_m=1e-4,
                          steps_per_contact=steps_per_contact)

    if gap0 is None:
        gap0 = v_in * build(1e-5).dt_s * (5 + phase)
    sim = build(gap0)
    m1, m2 = sim.model.mass_kg
    kn = math.pi * min(r1, r2) ** 2 * E_STAR / (r1 + r2)
    e, t_c = closed_form(kn, m1 * m2 / (m1 + m2), beta)
    return sim, v_in, gap0 / v_in, e, t_c


def _ball_wall(params, rho, beta, steps_per_contact, phase):
    r, v_in = 1.2e-3, 0.5

    def build(gap):
        m = Model()
        m.add_balls([[0.0, 0.0, r + gap]], [r], density_kg_m3=rho)
        m.vel_m_s[0] = [0.0, 0.0, -v_in]
        m.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
        return Simulation(m, params(dp_nratio=beta, dp_sratio=beta), skin_m=1e-4,
                          steps_per_contact=steps_per_contact)

    gap0 = v_in * build(1e-5).dt_s * (5 + phase)
    sim = build(gap0)
    e, t_c = closed_form(math.pi * r * E_STAR, sim.model.mass_kg[0], beta)
    return sim, v_in, gap0 / v_in, e, t_c


def _rebound(sim, v_in, t_in, t_c, wall):
    """Run through the contact; (v_out / v_in, contact duration) read in free flight."""
    m = sim.model
    sim.cycle(int((t_in + 1.3 * t_c) / sim.dt_s) + 3)
    if wall:
        v_out, gap = m.vel_m_s[0, 2], m.pos_m[0, 2] - m.radius_m[0]
    else:
        v_out = m.vel_m_s[1, 0] - m.vel_m_s[0, 0]
        gap = m.pos_m[1, 0] - m.pos_m[0, 0] - m.radius_m.sum()
    assert gap > 0 and v_out > 0, "still in contact or no rebound"
    return v_out / v_in, m.time_s - gap / v_out - t_in


@pytest.mark.parametrize("wall", [False, True], ids=["ball-ball", "ball-wall"])
@pytest.mark.parametrize("beta", sorted(STEPS_FOR_1PC))
def test_automatic_step_resolves_the_contact_before_it_forms(beta, wall, params, rho):
    """The pieces start apart (in the neighbour list, not touching): the automatic step
    already gives the contact at least steps_per_contact (20) steps; for the ball on the
    wall that bound is what sets the step (the stiffness bound alone left 6 - 9)."""
    setup = _ball_wall if wall else _ball_ball
    sim, v_in, t_in, e, t_c = setup(params, rho, beta, 20.0, 0.5)
    assert sim.model.step == 0 and t_in > 0
    assert t_c / sim.dt_s >= 20.0 * (1 - 1e-12)
    if wall:
        assert t_c / sim.dt_s == pytest.approx(20.0, rel=1e-12)


def test_automatic_step_counts_the_pairs_apart_in_the_neighbour_list(params, rho):
    """Constant stiffness (kn the same against a wall): the pair's t_c, with the reduced
    mass, is below the wall's and sets the step while the pair is in the neighbour list,
    touching or not; out of the list (beyond the skin) it does not."""
    kn = 2e5
    p = params(kn_const_N_m=kn, ks_const_N_m=kn, dp_nratio=0.2)
    r = 1e-3

    def dt_at(gap):
        m = Model()
        m.add_balls([[0.0, 0.0, 0.0], [2 * r + gap, 0.0, 0.0]], [r, r], density_kg_m3=rho)
        return Simulation(m, p, skin_m=1e-4).dt_s, m.mass_kg[0]

    dt_near, mass = dt_at(5e-5)                  # apart, inside the skin
    dt_far, _ = dt_at(5e-4)                      # beyond the skin: not a pair
    _, t_pair = closed_form(kn, 0.5 * mass, 0.2)
    _, t_wall = closed_form(kn, mass, 0.2)
    assert dt_near == pytest.approx(t_pair / 20.0, rel=1e-12)
    assert dt_far == pytest.approx(t_wall / 20.0, rel=1e-12)


@pytest.mark.parametrize("wall", [False, True], ids=["ball-ball", "ball-wall"])
@pytest.mark.parametrize("beta", sorted(STEPS_FOR_1PC))
def test_restitution_and_duration_at_the_automatic_step_within_1_percent(beta, wall, params,
                                                                         rho):
    """e and t_c at the automatic step, steps_per_contact = STEPS_FOR_1PC[beta], to 1 % of
    the closed forms for contacts beginning anywhere in a step."""
    setup = _ball_wall if wall else _ball_ball
    for phase in PHASES:
        sim, v_in, t_in, e, t_c = setup(params, rho, beta, STEPS_FOR_1PC[beta], phase)
        ratio, duration = _rebound(sim, v_in, t_in, t_c, wall)
        assert ratio == pytest.approx(e, rel=1e-2), f"phase {phase}"
        assert duration == pytest.approx(t_c, rel=1e-2), f"phase {phase}"


@pytest.mark.parametrize("beta", sorted(STEPS_FOR_1PC))
def test_restitution_error_at_the_default_step_is_first_order(beta, params, rho):
    """Ball on a wall at the default automatic step (20 steps per contact) and at 40: the
    worst restitution error over the entry phase halves (first order, the scheme's, not an
    unresolved contact's) and stays below (2 + 2 beta) beta w0 dt (the dashpot's switching
    impulse c v dt relative to the rebound, 2 beta w0 dt, and its half-step lag); the
    duration is within 3 %."""
    worst = []
    for n in (20.0, 40.0):
        errs = []
        for phase in np.linspace(0.05, 0.95, 10):
            sim, v_in, t_in, e, t_c = _ball_wall(params, rho, beta, n, phase)
            ratio, duration = _rebound(sim, v_in, t_in, t_c, True)
            errs.append(abs(ratio / e - 1.0))
            assert duration == pytest.approx(t_c, rel=3e-2)
        w0_dt = math.pi / (n * math.sqrt(1.0 - beta * beta))    # w0 dt at dt = t_c / n
        assert max(errs) < (2.0 + 2.0 * beta) * beta * w0_dt
        worst.append(max(errs))
    assert worst[1] / worst[0] == pytest.approx(0.5, abs=0.1)
