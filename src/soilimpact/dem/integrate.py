"""Law of motion: PFC-like central differences (leapfrog), local damping, time step.

Velocities live at half steps: v(t + dt/2) = v(t - dt/2) + (F(t)/m + g) dt, then
x(t + dt) = x(t) + v(t + dt/2) dt; spins likewise with the torque and the sphere's moment of
inertia. Local (non-viscous) damping, Cundall's form used by PFC, adds per degree of freedom
F_d = -alpha |F| sign(v); it is meant for quasi-static stages only.

Fixed balls keep their velocity and spin (a prescribed motion; zero for a support) and the
work their supports do is booked. Pebbles are skipped here: their clump moves them.
"""
import math

import numpy as np
from numba import njit

from .contact import ball_ball_stiffness, ball_wall_stiffness, dashpot_coefficients
from .forces import ERR_NONFINITE
from .state import sphere_inertia


@njit(cache=True, inline="always")
def damped(f, v, local_damping, dt):
    """A force (or torque) f with local damping against the velocity (spin) v, and the
    energy the damping took in the step (0.0 where it does not act: e - 0.0 is e)."""
    if local_damping > 0.0 and v != 0.0:
        fd = -local_damping * abs(f) * (1.0 if v > 0.0 else -1.0)
        return f + fd, fd * v * dt
    return f, 0.0


@njit(cache=True)
def integrate_balls(pos, vel, angvel, force, torque, mass, inertia, fixed, body, gravity,
                    local_damping, dt, energy, err):
    e_grav = 0.0
    e_local = 0.0
    e_fixed = 0.0
    for i in range(pos.shape[0]):
        if body[i] >= 0:
            continue
        if fixed[i]:
            e_fixed -= (force[i, 0] * vel[i, 0] + force[i, 1] * vel[i, 1]
                        + force[i, 2] * vel[i, 2]) * dt
            e_fixed -= (torque[i, 0] * angvel[i, 0] + torque[i, 1] * angvel[i, 1]
                        + torque[i, 2] * angvel[i, 2]) * dt
            for k in range(3):
                pos[i, k] += vel[i, k] * dt
            continue
        m = mass[i]
        inv_m = 1.0 / m
        inv_i = 1.0 / inertia[i]
        for k in range(3):
            f = force[i, k] + m * gravity[k]
            v = vel[i, k]
            f, de = damped(f, v, local_damping, dt)
            e_local -= de
            v += f * inv_m * dt
            e_grav += m * gravity[k] * v * dt
            vel[i, k] = v
            pos[i, k] += v * dt
            t = torque[i, k]
            w = angvel[i, k]
            t, de = damped(t, w, local_damping, dt)
            e_local -= de
            angvel[i, k] = w + t * inv_i * dt
        if not (math.isfinite(vel[i, 0]) and math.isfinite(vel[i, 1])
                and math.isfinite(vel[i, 2])):
            err[0] = ERR_NONFINITE
            err[1] = i
            err[2] = i
    energy[5] += e_local
    energy[7] += e_grav
    energy[8] += e_fixed


@njit(cache=True)
def integrate_walls(wpoint, wvel, wmass, wactive, wforce, gravity, dt, energy):
    """Driven walls move at their velocity; walls with mass are free rigid translators,
    pulled by gravity too, whose work on them is booked as on the balls (with the new
    half-step velocity), as their kinetic energy is in the balance."""
    e_grav = 0.0
    for w in range(wpoint.shape[0]):
        if not wactive[w]:
            continue
        if wmass[w] > 0.0:
            for k in range(3):
                v = wvel[w, k] + (wforce[w, k] / wmass[w] + gravity[k]) * dt
                e_grav += wmass[w] * gravity[k] * v * dt
                wvel[w, k] = v
        for k in range(3):
            wpoint[w, k] += wvel[w, k] * dt
    energy[7] += e_grav


@njit(cache=True)
def kinetic_energy(vel, angvel, mass, inertia, body, fixed):
    e = 0.0
    for i in range(vel.shape[0]):
        if body[i] >= 0:
            continue
        e += 0.5 * mass[i] * (vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2)
        e += 0.5 * inertia[i] * (angvel[i, 0] ** 2 + angvel[i, 1] ** 2 + angvel[i, 2] ** 2)
    return e


@njit(cache=True, inline="always")
def damped_half_period(kn, c, m_osc):
    """t_c = pi / w_d of the mass m_osc on a spring kn with a dashpot c: the duration of a
    normal contact (pi / w0 when overdamped: no rebound, but its natural period is still
    to be resolved)."""
    w0 = math.sqrt(kn / m_osc)
    zeta = c / (2.0 * math.sqrt(kn * m_osc))
    if zeta < 1.0:
        return math.pi / (w0 * math.sqrt(1.0 - zeta * zeta))
    return math.pi / w0


@njit(cache=True)
def contact_duration(pair_i, pair_j, radius, mass, fixed, wmass, wactive, emod, ks_over_kn,
                     beta_n, kn_const=0.0, gamma_n=0.0):
    """Shortest damped normal contact duration t_c (``damped_half_period``) of every pair of
    the neighbour list, touching or not (the contacts about to form count), and of every
    free ball or pebble against a rigid wall (whether one is near or not, as the stiffness
    bound counts one) and against each active wall with mass.

    The law's dashpot c = 2 beta_n sqrt(m_c kn) + m_c gamma_n (m_c of the stored masses: a
    pebble's is its clump's); the mass that oscillates is m_c, or the free ball's own mass
    against a fixed ball (held: it does not move back)."""
    tc = np.inf
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        fi = fixed[i] != 0
        fj = fixed[j] != 0
        if fi and fj:
            continue
        kn, ks = ball_ball_stiffness(radius[i], radius[j], emod, ks_over_kn, kn_const, 0.0)
        mc = mass[i] * mass[j] / (mass[i] + mass[j])
        cn, cs = dashpot_coefficients(mc, kn, ks, beta_n, 0.0, gamma_n)
        m_osc = mass[j] if fi else (mass[i] if fj else mc)
        tc = min(tc, damped_half_period(kn, cn, m_osc))
    for i in range(radius.shape[0]):
        if fixed[i]:
            continue
        kn, ks = ball_wall_stiffness(radius[i], emod, ks_over_kn, kn_const, 0.0)
        cn, cs = dashpot_coefficients(mass[i], kn, ks, beta_n, 0.0, gamma_n)
        tc = min(tc, damped_half_period(kn, cn, mass[i]))
        for w in range(wmass.shape[0]):
            if wactive[w] and wmass[w] > 0.0:
                mc = mass[i] * wmass[w] / (mass[i] + wmass[w])
                cn, cs = dashpot_coefficients(mc, kn, ks, beta_n, 0.0, gamma_n)
                tc = min(tc, damped_half_period(kn, cn, mc))
    return tc


@njit(cache=True)
def contact_stiffness_sums(pair_i, pair_j, pair_bonded, pos, radius, emod, ks_over_kn, fn_,
                           fs_, kn_const, ks_const):
    """Per ball, the sums over its touching (or bonded) pairs of kn fn_ + ks fs_ and of
    ks fs_ r^2 (fn_, fs_: the dashpots' stiffness inflation): ``stiffness_timestep``'s k."""
    n = pos.shape[0]
    kt = np.zeros(n)
    kr = np.zeros(n)
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        d = math.sqrt((pos[j, 0] - pos[i, 0]) ** 2 + (pos[j, 1] - pos[i, 1]) ** 2
                      + (pos[j, 2] - pos[i, 2]) ** 2)
        if d > radius[i] + radius[j] and pair_bonded[p] == 0:
            continue
        kn, ks = ball_ball_stiffness(radius[i], radius[j], emod, ks_over_kn, kn_const, ks_const)
        k = kn * fn_ + ks * fs_
        kt[i] += k
        kt[j] += k
        kr[i] += ks * fs_ * radius[i] ** 2
        kr[j] += ks * fs_ * radius[j] ** 2
    return kt, kr


@njit(cache=True)
def ball_critical_steps(pair_i, pair_j, pair_bonded, pos, radius, mass, inertia, body, fixed,
                        emod, ks_over_kn, beta_n, beta_s, kn_const=0.0, ks_const=0.0):
    """Per ball, the critical steps sqrt(m / k) (translation) and sqrt(I / k_rot) (rotation)
    of ``stiffness_timestep``, its contacts and one wall contact's worth counted the same
    way; inf for fixed balls and pebbles (their clump's step is the clump's)."""
    n = pos.shape[0]
    fn_ = 1.0 / (math.sqrt(1.0 + beta_n * beta_n) - beta_n) ** 2
    fs_ = 1.0 / (math.sqrt(1.0 + beta_s * beta_s) - beta_s) ** 2
    kt, kr = contact_stiffness_sums(pair_i, pair_j, pair_bonded, pos, radius, emod, ks_over_kn,
                                    fn_, fs_, kn_const, ks_const)
    dt_t = np.full(n, np.inf)
    dt_r = np.full(n, np.inf)
    for i in range(n):
        if body[i] >= 0 or fixed[i]:
            continue
        knw, ksw = ball_wall_stiffness(radius[i], emod, ks_over_kn, kn_const, ks_const)
        dt_t[i] = math.sqrt(mass[i] / (kt[i] + knw * fn_ + ksw * fs_))
        dt_r[i] = math.sqrt(inertia[i] / (kr[i] + ksw * fs_ * radius[i] ** 2))
    return dt_t, dt_r


def density_scaling(model, params, quantile=0.5):
    """PFC's density scaling (``model mechanical timestep scale``) for a quasi-static stage:
    inertial masses and moments of inertia raised so that no free ball's critical step
    (``ball_critical_steps``, its current contacts) is below the ``quantile`` of the
    balls' translational ones; none is lowered. The step then follows the bulk of the
    balls instead of the smallest ones and the rotational bound that ks = 100 kn sets.
    A stage's answer does not depend on its inertia as long as it stays quasi-static (a
    rate check says so). The masses it changes are the model's (a copy for that stage);
    gravity would act on the raised masses, so a stage under gravity cannot use it as is.

    Returns (mass factors, inertia factors), per ball, >= 1."""
    m, p = model, params
    dt_t, dt_r = ball_critical_steps(m.pair_i, m.pair_j, m.pair_bonded, m.pos_m, m.radius_m,
                                     m.mass_kg, m.inertia_kg_m2, m.body, m.fixed, p.emod_Pa,
                                     p.ks_over_kn, p.dp_nratio, p.dp_sratio, p.kn_const_N_m,
                                     p.ks_const_N_m)
    free = np.isfinite(dt_t)
    if not free.any():
        return np.ones(m.n_balls), np.ones(m.n_balls)
    target = float(np.quantile(dt_t[free], quantile))
    # fixed balls and pebbles have infinite steps: (target / inf)^2 = 0, factor 1
    fm = np.maximum(1.0, (target / dt_t) ** 2)
    fi = np.maximum(1.0, (target / dt_r) ** 2)
    m.mass_kg = m.mass_kg * fm
    m.inertia_kg_m2 = m.inertia_kg_m2 * fi
    return fm, fi


def rotational_scaling(model, params, on=True):
    """Density scaling of the rotation only, for a quasi-static stage under gravity: each
    free ball's moment of inertia is raised (never lowered) so that its rotational critical
    step sqrt(I / k_rot) equals its translational one sqrt(m / k) (``ball_critical_steps``),
    which removes the rotational bound of ks = 100 kn from the automatic step. The masses
    are left physical, so gravity pulls each ball with its own weight and the translation
    is the unscaled one; only the spins are slower (why the full ``density_scaling`` cannot
    run under gravity, and this can).

    Both sums of ``ball_critical_steps`` run over the same contacts, each with the same
    ks / kn and lever arm r, so the factor m r^2 ks fs / (I (kn fn + ks fs)) does not depend
    on which contacts a ball has (2.46 for ks = 100 kn, 1.02 for ks = kn, at the study's
    dashpot ratios): it is set once for a stage, and contacts may come and go.

    Sets model.inertia_kg_m2 of every free ball to sphere_inertia(m, r) times its factor
    (on) or to sphere_inertia(m, r) itself (off), whatever it was before, so that applying
    it twice, or after a checkpoint of a scaled stage, gives the same bits. Pebbles (their
    clump's inertia) are not touched. Returns the factors (1 for fixed balls, pebbles, and
    when off)."""
    m, p = model, params
    fn_ = 1.0 / (math.sqrt(1.0 + p.dp_nratio ** 2) - p.dp_nratio) ** 2
    fs_ = 1.0 / (math.sqrt(1.0 + p.dp_sratio ** 2) - p.dp_sratio) ** 2
    spheres = m.body < 0
    free = spheres & (m.fixed == 0)
    physical = sphere_inertia(m.mass_kg, m.radius_m)
    factor = np.ones(m.n_balls)
    if on:
        for i in np.flatnonzero(free):
            kn, ks = ball_wall_stiffness(m.radius_m[i], p.emod_Pa, p.ks_over_kn,
                                         p.kn_const_N_m, p.ks_const_N_m)
            factor[i] = max(1.0, m.mass_kg[i] * m.radius_m[i] ** 2 * ks * fs_
                            / (physical[i] * (kn * fn_ + ks * fs_)))
    inertia = m.inertia_kg_m2.copy()
    inertia[spheres] = physical[spheres] * factor[spheres]
    m.inertia_kg_m2 = inertia
    return factor


@njit(cache=True)
def stiffness_timestep(pair_i, pair_j, pair_bonded, pos, radius, mass, inertia, body, fixed,
                       bpos, bmass, binertia, wkind, wactive, emod, ks_over_kn, beta_n, beta_s,
                       kn_const=0.0, ks_const=0.0):
    """Largest stable step sqrt(m / k) over all bodies, PFC style, before the safety factor.

    k sums, per body, kn + ks of its current (and just-touching) contacts and of its bonded
    pairs (a bond carries its springs at a gap too); the rotational
    stiffness sums ks a^2 with a the lever arm. Dashpots inflate the stiffness by
    1 / (sqrt(1 + beta^2) - beta)^2 (Itasca's rule). Every ball also counts one wall contact
    (a wall it may touch, or the first new contact), so free flight never yields an
    unbounded step. (This bound is about stability, which leapfrog keeps up to
    2 sqrt(m / k): with the wall contact's worth counted, the contacts about to form do not
    break it; their resolution is ``contact_duration``'s.)
    """
    n = pos.shape[0]
    fn_ = 1.0 / (math.sqrt(1.0 + beta_n * beta_n) - beta_n) ** 2
    fs_ = 1.0 / (math.sqrt(1.0 + beta_s * beta_s) - beta_s) ** 2
    kt, kr = contact_stiffness_sums(pair_i, pair_j, pair_bonded, pos, radius, emod, ks_over_kn,
                                    fn_, fs_, kn_const, ks_const)
    nb = bmass.shape[0]
    bk = np.zeros(nb)
    br = np.zeros(nb)
    bw = np.zeros(nb)          # one wall contact's worth per clump (its stiffest pebble)
    bwr = np.zeros(nb)
    dt = np.inf
    for i in range(n):
        knw, ksw = ball_wall_stiffness(radius[i], emod, ks_over_kn, kn_const, ks_const)
        kw = knw * fn_ + ksw * fs_
        if body[i] >= 0:
            b = body[i]
            arm2 = ((pos[i, 0] - bpos[b, 0]) ** 2 + (pos[i, 1] - bpos[b, 1]) ** 2
                    + (pos[i, 2] - bpos[b, 2]) ** 2) + radius[i] ** 2
            bk[b] += kt[i]
            br[b] += kt[i] * arm2
            bw[b] = max(bw[b], kw)
            bwr[b] = max(bwr[b], kw * arm2)
            continue
        if fixed[i]:
            continue
        # one wall contact's worth on top: covers a wall contact or the first new contact
        k = kt[i] + kw
        krot = kr[i] + ksw * fs_ * radius[i] ** 2
        dt = min(dt, math.sqrt(mass[i] / k), math.sqrt(inertia[i] / krot))
    for b in range(nb):
        # as for balls, one wall contact's worth on top: a clump touching only walls (or
        # nothing) would otherwise get an unbounded step
        if bk[b] + bw[b] > 0.0:
            dt = min(dt, math.sqrt(bmass[b] / (bk[b] + bw[b])))
            imin = min(binertia[b, 0], binertia[b, 1], binertia[b, 2])
            if imin > 0.0 and br[b] + bwr[b] > 0.0:
                dt = min(dt, math.sqrt(imin / (br[b] + bwr[b])))
    return dt
