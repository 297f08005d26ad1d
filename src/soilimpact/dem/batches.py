"""The contact law of the fast kernels, in batches of ``KB`` contacts.

The sweep (sweep.py) gathers the geometry of a batch of contacts into a buffer; the law is
then evaluated over the whole batch in loops that LLVM vectorizes (``law_batch``: the
branch-free form ``contact.linear_unbonded`` of the law; ``pair_constants_batch``: the
ball-ball constants of ``contact.pair_constants``),
and the lanes that form does not cover (bonded contacts, kn * overlap <= 0) are redone by
``contact.linear_cbond`` itself (``law_fallback``). Same operations on the same operands as
the reference loop (forces.py), so the same bits.

Also here: the dashpot power of a contact's first and last step (forces.py), called out of
line from the sweep's rare branches.
"""
from numba import njit

from .contact import (
    dashpot_power,
    linear_cbond,
    linear_unbonded,
    normal_cross,
    pair_constants,
    total_force,
)
from .forces import dashpot_du_term, pair_dashpot_power, wall_dashpot_power

# A batch buffer holds KB contacts: field f of contact k at buf[f * KS + k] (one array, so
# that LLVM sees no possible aliasing and vectorizes the loops over a batch). 128: fewer,
# longer vector loops and fewer hand-overs from the pairs to the walls and the law of
# motion than 32, faster than 64 and 256 (benchmarks/RUNS.md, Runs R - T).
KB = 128
KS = KB + 8             # row stride: rows 4 KiB apart would alias in the L1 cache
# law inputs
F_NX, F_NY, F_NZ, F_OV, F_VX, F_VY, F_VZ, F_SX, F_SY, F_SZ = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
F_KN, F_KS, F_CN, F_CS, F_FR, F_AI, F_AJ = 10, 11, 12, 13, 14, 15, 16
# law outputs
O_FX, O_FY, O_FZ, O_CX, O_CY, O_CZ = 17, 18, 19, 20, 21, 22
O_SX, O_SY, O_SZ, O_FN, O_DASH, O_SLIP, O_BOND, O_FLAG = 23, 24, 25, 26, 27, 28, 29, 30
# radii and masses of the two balls (pairs: the law's constants are formed from them)
R_RI, R_RJ, R_MI, R_MJ = 31, 32, 33, 34
# the dashpot work's second-order remainder (forces.dashpot_du_term): its inputs, output
F_IM, F_IR, O_DU = 35, 36, 37
NF = 38
FLAG_FALLBACK = 1.0     # not an unbonded contact with kn * overlap > 0: the full law


@njit(cache=True)
def pair_state_power(dx, dy, dz, ri, rj, mi, mj, vi, wi, vj, wj, fs, bonded, law, dt):
    """forces.pair_dashpot_power, out of line: a rare branch of the loops (inlined, its code
    made them slower)."""
    return pair_dashpot_power(dx, dy, dz, ri, rj, mi, mj, vi, wi, vj, wj, fs, bonded, law, dt)


@njit(cache=True)
def pair_power_call(dx, dy, dz, ri, rj, mi, mj, vi, wi, vj, wj, law, dt):
    """pair_state_power of an unbonded pair without shear history (one that separated)."""
    return pair_dashpot_power(dx, dy, dz, ri, rj, mi, mj, vi, wi, vj, wj, (0.0, 0.0, 0.0), 0,
                              law, dt)


@njit(cache=True)
def wall_power_call(overlap, nx, ny, nz, r, v, w, wv, kn, ks, cn, cs, fric, dp_mode, dt):
    """forces.wall_dashpot_power, out of line (as pair_power_call)."""
    return wall_dashpot_power(overlap, nx, ny, nz, r, v, w, wv, kn, ks, cn, cs, fric, dp_mode,
                              dt)


@njit(cache=True, inline="always")
def put3(buf, f, k, x, y, z):
    """A vector's x, y, z into the fields f, f + 1, f + 2 of lane k (F_NX, F_VX, F_SX, O_FX,
    O_CX, O_SX: the rows of a vector's components are consecutive)."""
    buf[f * KS + k] = x
    buf[(f + 1) * KS + k] = y
    buf[(f + 2) * KS + k] = z


@njit(cache=True, inline="always")
def get3(buf, f, k):
    """The vector in the fields f, f + 1, f + 2 of lane k (as put3)."""
    return buf[f * KS + k], buf[(f + 1) * KS + k], buf[(f + 2) * KS + k]


@njit(cache=True, inline="always")
def law_inputs(buf, k):
    """Lane k's normal, overlap and relative velocity from the buffer (law_batch and
    law_fallback)."""
    return (buf[F_NX * KS + k], buf[F_NY * KS + k], buf[F_NZ * KS + k], buf[F_OV * KS + k],
            buf[F_VX * KS + k], buf[F_VY * KS + k], buf[F_VZ * KS + k])


@njit(cache=True, inline="always")
def store_law(buf, k, nx, ny, nz, vrx, vry, vrz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz,
              d_slip, d_bond, dt):
    """The law's results for lane k into the buffer: the total force F on piece 2, n x F,
    the shear and linear normal forces, the dashpot's -F_d . u dt, slip and bond energies
    (law_batch and law_fallback)."""
    fx, fy, fz = total_force(nx, ny, nz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz)
    cx, cy, cz = normal_cross(nx, ny, nz, fx, fy, fz)
    put3(buf, O_FX, k, fx, fy, fz)
    put3(buf, O_CX, k, cx, cy, cz)
    put3(buf, O_SX, k, fsx, fsy, fsz)
    buf[O_FN * KS + k] = fn
    buf[O_DASH * KS + k] = dashpot_power(nx, ny, nz, vrx, vry, vrz, fdn, fdx, fdy, fdz) * dt
    buf[O_SLIP * KS + k] = d_slip
    buf[O_BOND * KS + k] = d_bond


@njit(cache=True, error_model="numpy")
def law_batch(n, buf, dp_mode, dt):
    """The law over the n contacts of a batch whose geometry is in the buffer (walls):
    ``linear_unbonded``, the total force F on piece 2, n x F, the energy terms, and
    O_FLAG = FLAG_FALLBACK where kn * overlap <= 0 (the caller redoes those lanes)."""
    for k in range(n):
        nx, ny, nz, overlap, vrx, vry, vrz = law_inputs(buf, k)
        kn = buf[F_KN * KS + k]
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, d_slip = linear_unbonded(
            nx, ny, nz, overlap, vrx, vry, vrz, buf[F_SX * KS + k], buf[F_SY * KS + k],
            buf[F_SZ * KS + k], kn, buf[F_KS * KS + k], buf[F_CN * KS + k],
            buf[F_CS * KS + k], buf[F_FR * KS + k], dp_mode, dt)
        store_law(buf, k, nx, ny, nz, vrx, vry, vrz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz,
                  d_slip, 0.0, dt)
        buf[O_FLAG * KS + k] = 0.0 if kn * overlap > 0.0 else FLAG_FALLBACK


@njit(cache=True, error_model="numpy")
def du_batch(n, buf, shear_dashpot, dt):
    """O_DU = forces.dashpot_du_term of the n contacts of a batch, once the law (and its
    fallback lanes) gave their forces: a loop of its own, which vectorizes. Without shear
    dashpots (cs = 0: the benchmark workloads) its shear part, 0, is not formed (nor F_IR
    gathered): the same bits."""
    if not shear_dashpot:
        for k in range(n):
            fnn = (buf[O_FX * KS + k] * buf[F_NX * KS + k]
                   + buf[O_FY * KS + k] * buf[F_NY * KS + k]
                   + buf[O_FZ * KS + k] * buf[F_NZ * KS + k])
            dun = dt * fnn * buf[F_IM * KS + k]
            buf[O_DU * KS + k] = 0.25 * dt * (buf[F_CN * KS + k] * dun * dun + 0.0)
        return
    for k in range(n):
        buf[O_DU * KS + k] = dashpot_du_term(
            buf[O_FX * KS + k], buf[O_FY * KS + k], buf[O_FZ * KS + k], buf[F_NX * KS + k],
            buf[F_NY * KS + k], buf[F_NZ * KS + k], buf[F_IM * KS + k], buf[F_IR * KS + k],
            buf[F_CN * KS + k], buf[F_CS * KS + k], dt)


@njit(cache=True, error_model="numpy")
def pair_constants_batch(n, buf, law):
    """kn, ks, cn, cs and the friction of the n ball-ball contacts of a batch, from their
    radii and masses in the buffer: ``pair_constants`` in a loop that vectorizes (the law's
    parameters, bundles.LawParams, read into locals before it).

    With constant stiffnesses and no critical-damping dashpots (beta_n = beta_s = 0, the
    benchmark workloads' law) ``ball_ball_stiffness`` returns (kn_const, ks_const) and the
    terms 2 * 0 * sqrt(m_c k) of ``dashpot_coefficients`` are exactly +0: they are not
    formed, the same bits with two square roots and a division fewer per contact."""
    fric = law.fric
    if law.kn_const > 0.0 and law.beta_n == 0.0 and law.beta_s == 0.0:
        kn_const = law.kn_const
        ks_const = law.ks_const
        gamma_n = law.gamma_n
        for k in range(n):
            mi = buf[R_MI * KS + k]
            mj = buf[R_MJ * KS + k]
            mc = mi * mj / (mi + mj)
            buf[F_KN * KS + k] = kn_const
            buf[F_KS * KS + k] = ks_const
            buf[F_CN * KS + k] = mc * gamma_n
            buf[F_CS * KS + k] = 0.0
            buf[F_FR * KS + k] = fric
        return
    for k in range(n):
        kn, ks, cn, cs = pair_constants(buf[R_RI * KS + k], buf[R_RJ * KS + k],
                                        buf[R_MI * KS + k], buf[R_MJ * KS + k], law)
        buf[F_KN * KS + k] = kn
        buf[F_KS * KS + k] = ks
        buf[F_CN * KS + k] = cn
        buf[F_CS * KS + k] = cs
        buf[F_FR * KS + k] = fric


@njit(cache=True, error_model="numpy")
def pair_law_batch(n, buf, law, dt):
    """``law_batch`` for ball-ball contacts: their constants first (``pair_constants_batch``,
    kept in the buffer for the fallback lanes)."""
    pair_constants_batch(n, buf, law)
    law_batch(n, buf, law.dp_mode, dt)


@njit(cache=True, error_model="numpy")
def law_fallback(k, buf, bonded, tenf, shearf, shear_limited, dp_mode, dt):
    """Lane k again with the full ``contact.linear_cbond`` (bonded contacts, kn * overlap
    <= 0); returns the new bond flag."""
    nx, ny, nz, overlap, vrx, vry, vrz = law_inputs(buf, k)
    fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
        nx, ny, nz, overlap, vrx, vry, vrz, buf[F_SX * KS + k], buf[F_SY * KS + k],
        buf[F_SZ * KS + k], bonded, buf[F_KN * KS + k], buf[F_KS * KS + k],
        buf[F_CN * KS + k], buf[F_CS * KS + k], buf[F_FR * KS + k], dp_mode,
        (tenf, shearf, shear_limited), dt)
    store_law(buf, k, nx, ny, nz, vrx, vry, vrz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, d_slip,
              d_bond, dt)
    return bnew
