"""PFC3D linear contact bond law (``linearcbond``) with viscous dashpots.

One contact, no loops: every function here is a small pure njit function of scalars, so the
law can be read (and tested) on its own and inlined into the force loops of ``forces.py``
(the reference loop) and of the fast kernels (``batches.py``, ``sweep.py``).

The law has two forms: ``linear_cbond`` (branches; any contact) and ``linear_unbonded``
(selects, so that a loop over contacts vectorizes; an unbonded contact whose linear normal
force is > 0, the fast kernels' batches), with the same operations on the same operands, so
the same bits (tests/dem/test_contact_forms.py); likewise ``rotate_shear`` and
``rotate_shear_select``, the shear history's rotation they share.

Conventions (shared by ball-ball, ball-pebble and ball-wall contacts):
- ``n`` is the unit normal pointing from piece 1 to piece 2; the overlap is positive when
  the pieces interpenetrate.
- ``vrel`` is the velocity of piece 2 relative to piece 1 *at the contact point*.
- Returned forces act on piece 2; piece 1 receives the opposite force.

PFC definitions followed (Itasca PFC 6/7 manual, ``linear`` and ``linearcbond``):
- linear normal force Fn = kn * overlap (lin_mode 0, absolute); no tension unless bonded;
- incremental shear force Fs <- Fs - ks * du_s, du_s the tangential relative displacement of
  the step, the stored Fs first rotated into the current tangent plane;
- Coulomb slip |Fs| <= fric * Fn on the linear part only (dashpot forces are separate);
- dashpot F_d = -c * v with c = 2 beta sqrt(m_c k) per direction; dp_mode 0 full,
  1 no normal tension from the dashpot, 2 no shear dashpot while sliding, 3 both;
- bond: carries tension; breaks in tension when -Fn > cb_tenf (both forces set to 0); breaks
  in shear when |Fs| > cb_shearf (forces kept, then the Coulomb/no-tension limits apply).
  Strict inequalities: with cb_shearf = 0 any non-zero shear force breaks the bond, and a
  bond under pure normal load survives (PFC's "zero strength" reading). ``shear_limited``
  False reads cb_shearf = 0 as "no shear limit" instead (a sensitivity option).

Rolling resistance, PFC's ``rrlinear`` (``rolling_resistance``; off unless rr_fric > 0, and
then applied by ``rolling.py`` to every ball-ball, ball-pebble and ball-wall contact):
- effective radius Rbar = 1 / (1/R1 + 1/R2) (ball-wall: the ball's R); rolling stiffness
  k_r = ks Rbar^2, ks the contact's shear stiffness;
- relative bending rotation increment dtheta_b = (w2 - w1) dt less its twist part along n;
- incremental rolling moment M_r <- M_r - k_r dtheta_b, the stored M_r first turned into the
  current contact plane (as the shear force); |M_r| <= rr_fric Rbar Fn, Fn = kn overlap the
  linear normal force; M_r acts on piece 2, -M_r on piece 1;
- only a contact in compression (Fn > 0) carries it; elsewhere M_r = 0, its stored energy
  |M_r|^2 / 2 k_r released (as the unbonded shear force's).
"""
import math

from numba import njit


@njit(cache=True, inline="always")
def ball_ball_stiffness(r1_m, r2_m, emod_Pa, ks_over_kn, kn_const=0.0, ks_const=0.0):
    """PFC deformability method, 3D ball-ball: kn = A E*/L, A = pi rbar^2, rbar = min R, L = R1+R2.

    ``kn_const`` > 0 replaces it by constant stiffnesses (the benchmark workloads' law).
    """
    if kn_const > 0.0:
        return kn_const, ks_const
    rbar = min(r1_m, r2_m)
    kn = math.pi * rbar * rbar * emod_Pa / (r1_m + r2_m)
    return kn, kn * ks_over_kn


@njit(cache=True, inline="always")
def ball_wall_stiffness(r_m, emod_Pa, ks_over_kn, kn_const=0.0, ks_const=0.0):
    """PFC deformability method, ball-facet: rbar = L = R, so kn = pi R E*."""
    if kn_const > 0.0:
        return kn_const, ks_const
    kn = math.pi * r_m * emod_Pa
    return kn, kn * ks_over_kn


@njit(cache=True, inline="always")
def dashpot_coefficients(m_contact_kg, kn, ks, beta_n, beta_s, gamma_n=0.0):
    """c = 2 beta sqrt(m_c k): beta is the fraction of critical damping of the contact's mass.

    ``gamma_n`` (1/s) adds LAMMPS's mass-proportional normal dashpot c = m_c gamma_n (the
    benchmark workloads' law; 0 in the study).
    """
    return (2.0 * beta_n * math.sqrt(m_contact_kg * kn) + m_contact_kg * gamma_n,
            2.0 * beta_s * math.sqrt(m_contact_kg * ks))


@njit(cache=True, inline="always")
def pair_constants(ri, rj, mi, mj, law):
    """(kn, ks, cn, cs) of a ball pair of radii ri, rj and masses mi, mj under ``law`` (the
    bundles.LawParams): the stiffnesses and the dashpots of the pair's contact mass."""
    kn, ks = ball_ball_stiffness(ri, rj, law.emod, law.ks_over_kn, law.kn_const, law.ks_const)
    mc = mi * mj / (mi + mj)
    cn, cs = dashpot_coefficients(mc, kn, ks, law.beta_n, law.beta_s, law.gamma_n)
    return kn, ks, cn, cs


@njit(cache=True, inline="always")
def wall_constants(r, m, wall_mass, law):
    """(kn, ks, cn, cs) of a ball of radius r and mass m on a wall under ``law``; the contact
    mass is the ball's against a driven wall (wall_mass <= 0), else the reduced mass."""
    kn, ks = ball_wall_stiffness(r, law.emod, law.ks_over_kn, law.kn_const, law.ks_const)
    mc = m if wall_mass <= 0.0 else m * wall_mass / (m + wall_mass)
    cn, cs = dashpot_coefficients(mc, kn, ks, law.beta_n, law.beta_s, law.gamma_n)
    return kn, ks, cn, cs


@njit(cache=True, inline="always")
def shear_projection(fsx, fsy, fsz, nx, ny, nz):
    """The stored shear force projected on the current tangent plane, and its squared
    magnitude before and after: (px, py, pz, old2, new2), the first half of
    ``rotate_shear``."""
    fsn = fsx * nx + fsy * ny + fsz * nz
    px = fsx - fsn * nx
    py = fsy - fsn * ny
    pz = fsz - fsn * nz
    old2 = fsx * fsx + fsy * fsy + fsz * fsz
    new2 = px * px + py * py + pz * pz
    return px, py, pz, old2, new2


@njit(cache=True, inline="always")
def rotate_shear(fsx, fsy, fsz, nx, ny, nz):
    """Keep the stored shear force in the current tangent plane, magnitude preserved.

    The contact plane turns with the pieces; projecting alone would shrink |Fs| by the
    cosine of the turn each step, so the projection is rescaled (as LAMMPS and PFC do).
    """
    px, py, pz, old2, new2 = shear_projection(fsx, fsy, fsz, nx, ny, nz)
    if new2 > 0.0 and old2 > new2:
        s = math.sqrt(old2 / new2)
        px *= s
        py *= s
        pz *= s
    return px, py, pz


@njit(cache=True, inline="always")
def rotate_shear_select(fsx, fsy, fsz, nx, ny, nz):
    """``rotate_shear`` with selects instead of a branch: the same operations on the same
    operands, so the same bits. The rescale factor is formed even where it is not used
    (0/0 for a zero history), so callers are compiled with ``error_model="numpy"``."""
    px, py, pz, old2, new2 = shear_projection(fsx, fsy, fsz, nx, ny, nz)
    rot = (new2 > 0.0) & (old2 > new2)
    s = math.sqrt(old2 / new2)
    px = px * s if rot else px
    py = py * s if rot else py
    pz = pz * s if rot else pz
    return px, py, pz


@njit(cache=True, inline="always")
def linear_cbond(nx, ny, nz, overlap_m, vrx, vry, vrz, fsx, fsy, fsz, bonded,
                 kn, ks, cn, cs, fric, dp_mode, bond_strength, dt_s):
    """One step of the linear contact bond law at one contact.

    Inputs: normal n (1 -> 2), overlap (> 0 compressive; may be < 0 only for a bonded
    contact), relative contact velocity of 2 w.r.t. 1 (the step's velocity, so the shear
    increment is vrel_t * dt), the stored shear force, bond flag, the contact's stiffnesses
    and dashpot coefficients.

    bond_strength = (tenf_N, shearf_N, shear_limited): the bond's tensile and shear
    strengths in N and whether the shear strength applies (docs/study.md §2).

    Returns (fn_lin, fsx, fsy, fsz, f_dash_n, fdx, fdy, fdz, bonded, d_slip_J, d_bond_J):
    the linear normal force (scalar along n) and shear force on piece 2, the dashpot normal
    scalar and shear vector, the new bond flag, and the energy dissipated this step by
    Coulomb slip and by bond breakage.
    """
    tenf_N, shearf_N, shear_limited = bond_strength
    vn = vrx * nx + vry * ny + vrz * nz            # > 0: pieces separating
    vtx = vrx - vn * nx
    vty = vry - vn * ny
    vtz = vrz - vn * nz

    fsx, fsy, fsz = rotate_shear(fsx, fsy, fsz, nx, ny, nz)
    fn = kn * overlap_m
    tx = fsx - ks * vtx * dt_s                     # trial shear force
    ty = fsy - ks * vty * dt_s
    tz = fsz - ks * vtz * dt_s
    d_slip = 0.0
    d_bond = 0.0

    if bonded:
        if fn < 0.0 and -fn > tenf_N:
            # tensile failure: both forces to zero; their stored energy is released
            d_bond = 0.5 * fn * fn / kn + 0.5 * (fsx * fsx + fsy * fsy + fsz * fsz) / ks
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, d_bond
        t_abs = math.sqrt(tx * tx + ty * ty + tz * tz)
        if shear_limited and t_abs > shearf_N:
            bonded = 0                              # shear failure: forces kept, limits below
        else:
            fsx, fsy, fsz = tx, ty, tz
    if not bonded:
        if fn <= 0.0:
            # no tension and no friction without a bond
            d_bond += 0.5 * fn * fn / kn + 0.5 * (tx * tx + ty * ty + tz * tz) / ks
            fn = 0.0
            fsx = fsy = fsz = 0.0
        else:
            t_abs = math.sqrt(tx * tx + ty * ty + tz * tz)
            limit = fric * fn
            if t_abs > limit:
                s = limit / t_abs
                fsx, fsy, fsz = tx * s, ty * s, tz * s
                d_slip = limit * (t_abs - limit) / ks
            else:
                fsx, fsy, fsz = tx, ty, tz
    sliding = (not bonded) and d_slip > 0.0

    fdn = -cn * vn
    if (dp_mode == 1 or dp_mode == 3) and (not bonded) and fn + fdn < 0.0:
        fdn = -fn                                   # the dashpot may not pull the pieces together
    if (dp_mode == 2 or dp_mode == 3) and sliding:
        fdx = fdy = fdz = 0.0
    else:
        fdx = -cs * vtx
        fdy = -cs * vty
        fdz = -cs * vtz
    return fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bonded, d_slip, d_bond


@njit(cache=True, inline="always")
def linear_unbonded(nx, ny, nz, overlap_m, vrx, vry, vrz, fsx, fsy, fsz, kn, ks, cn, cs, fric,
                    dp_mode, dt_s):
    """``linear_cbond`` for an unbonded contact whose linear normal force kn * overlap is
    > 0, written with selects instead of branches, so that a loop over contacts
    vectorizes: the same operations on the same operands, so the same bits
    (tests/dem/test_contact_forms.py). Where kn * overlap <= 0 (or for a bonded contact)
    its results are not those of ``linear_cbond``; the caller redoes such contacts with it.
    Quotients are formed even where they are not used (0/0 for a zero history or a zero
    trial force), so callers are compiled with ``error_model="numpy"``.

    Inputs as ``linear_cbond`` (no bond, no bond strengths). Returns (fn_lin, fsx, fsy,
    fsz, f_dash_n, fdx, fdy, fdz, d_slip_J): ``linear_cbond``'s first eight results and
    its slip energy (bonded is 0 and d_bond_J 0.0 where the form applies).
    """
    vn = vrx * nx + vry * ny + vrz * nz
    vtx = vrx - vn * nx
    vty = vry - vn * ny
    vtz = vrz - vn * nz
    px, py, pz = rotate_shear_select(fsx, fsy, fsz, nx, ny, nz)
    fn = kn * overlap_m
    tx = px - ks * vtx * dt_s
    ty = py - ks * vty * dt_s
    tz = pz - ks * vtz * dt_s
    t_abs = math.sqrt(tx * tx + ty * ty + tz * tz)
    limit = fric * fn
    slide = t_abs > limit
    s = limit / t_abs
    gx = tx * s if slide else tx
    gy = ty * s if slide else ty
    gz = tz * s if slide else tz
    d_slip = limit * (t_abs - limit) / ks if slide else 0.0
    sliding = d_slip > 0.0
    fdn = -cn * vn
    fdn = -fn if ((dp_mode == 1) | (dp_mode == 3)) & (fn + fdn < 0.0) else fdn
    nod = ((dp_mode == 2) | (dp_mode == 3)) & sliding
    fdx = 0.0 if nod else -cs * vtx
    fdy = 0.0 if nod else -cs * vty
    fdz = 0.0 if nod else -cs * vtz
    return fn, gx, gy, gz, fdn, fdx, fdy, fdz, d_slip


# ---- the contact's kinematics and the law's results, shared by the reference loop
# (forces.py) and the fast kernels (batches.py, sweep.py): one expression, the same bits


@njit(cache=True, inline="always")
def contact_arms(dx, dy, dz, d, ri, rj, overlap):
    """The unit normal n = (dx, dy, dz) / d (d > 0) of a ball pair and the centre -> contact
    point distances ai, aj of its two balls (radii ri, rj)."""
    return dx / d, dy / d, dz / d, ri - 0.5 * overlap, rj - 0.5 * overlap


@njit(cache=True, inline="always")
def relative_velocity(vi, wi, vj, wj, nx, ny, nz, ai, aj):
    """Velocity of ball j relative to ball i at the contact point (velocities vi, vj and
    spins wi, wj: 3-tuples; lever arms ai, aj along n)."""
    vix = vi[0] + ai * (wi[1] * nz - wi[2] * ny)
    viy = vi[1] + ai * (wi[2] * nx - wi[0] * nz)
    viz = vi[2] + ai * (wi[0] * ny - wi[1] * nx)
    vjx = vj[0] - aj * (wj[1] * nz - wj[2] * ny)
    vjy = vj[1] - aj * (wj[2] * nx - wj[0] * nz)
    vjz = vj[2] - aj * (wj[0] * ny - wj[1] * nx)
    return vjx - vix, vjy - viy, vjz - viz


@njit(cache=True, inline="always")
def wall_relative_velocity(v, w, wv, nx, ny, nz, a):
    """Velocity of a ball (velocity v, spin w: 3-tuples; lever arm a) relative to a wall
    moving at wv, at the contact point (n from the wall to the ball)."""
    return (v[0] - a * (w[1] * nz - w[2] * ny) - wv[0],
            v[1] - a * (w[2] * nx - w[0] * nz) - wv[1],
            v[2] - a * (w[0] * ny - w[1] * nx) - wv[2])


@njit(cache=True, inline="always")
def total_force(nx, ny, nz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz):
    """The total force on piece 2 of the law's linear and dashpot parts."""
    return ((fn + fdn) * nx + fsx + fdx, (fn + fdn) * ny + fsy + fdy,
            (fn + fdn) * nz + fsz + fdz)


@njit(cache=True, inline="always")
def normal_cross(nx, ny, nz, fx, fy, fz):
    """n x F (the torque of F per unit lever arm, up to sign)."""
    return ny * fz - nz * fy, nz * fx - nx * fz, nx * fy - ny * fx


@njit(cache=True, inline="always")
def dashpot_power(nx, ny, nz, vrx, vry, vrz, fdn, fdx, fdy, fdz):
    """-F_d . u: the power the dashpot force (normal part fdn along n, shear part fd)
    takes out at the relative velocity u = vr."""
    vn = vrx * nx + vry * ny + vrz * nz
    return -(fdn * vn + fdx * vrx + fdy * vry + fdz * vrz)


@njit(cache=True, inline="always")
def spring_energy(fn, fsx, fsy, fsz, kn, ks):
    """Energy stored in a contact's linear normal and shear springs."""
    return 0.5 * fn * fn / kn + 0.5 * (fsx * fsx + fsy * fsy + fsz * fsz) / ks


@njit(cache=True, inline="always")
def rolling_resistance(nx, ny, nz, wrx, wry, wrz, mx, my, mz, fn, kr, rr_fric, rbar, dt_s):
    """One step of PFC's rolling resistance linear model (``rrlinear``, module docstring) at
    one contact: normal n (1 -> 2), spin of piece 2 relative to piece 1 wr (rad/s), the
    stored rolling moment M (N m, on piece 2), the linear normal force fn (N), the rolling
    stiffness kr = ks rbar^2 (N m/rad), rr_fric and rbar (m).

    Returns (mx, my, mz, d_slip_J, d_release_J): the new moment on piece 2, the energy
    dissipated at the moment limit rr_fric rbar fn (as the Coulomb slip's, limit times the
    excess over kr) and that released by a contact not in compression (fn <= 0: M = 0).
    """
    mx, my, mz = rotate_shear(mx, my, mz, nx, ny, nz)
    if fn <= 0.0 or kr <= 0.0:
        d_release = 0.5 * (mx * mx + my * my + mz * mz) / kr if kr > 0.0 else 0.0
        return 0.0, 0.0, 0.0, 0.0, d_release
    wn = wrx * nx + wry * ny + wrz * nz            # twist: not resisted
    tx = mx - kr * (wrx - wn * nx) * dt_s          # trial moment
    ty = my - kr * (wry - wn * ny) * dt_s
    tz = mz - kr * (wrz - wn * nz) * dt_s
    t_abs = math.sqrt(tx * tx + ty * ty + tz * tz)
    limit = rr_fric * rbar * fn
    if t_abs > limit:
        s = limit / t_abs
        return tx * s, ty * s, tz * s, limit * (t_abs - limit) / kr, 0.0
    return tx, ty, tz, 0.0, 0.0


@njit(cache=True, inline="always")
def rolling_energy(mx, my, mz, kr):
    """Energy stored in a contact's rolling spring, |M|^2 / 2 k_r."""
    return 0.5 * (mx * mx + my * my + mz * mz) / kr if kr > 0.0 else 0.0
