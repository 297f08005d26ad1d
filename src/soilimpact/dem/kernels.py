"""The production DEM cycle: the law and the force sums of ``engine.advance`` (the plain
reference loop over ``forces.pair_forces``, ``forces.wall_forces`` and
``integrate.integrate_balls``), made fast. Same trajectories, bit for bit.

Per neighbour rebuild (``prepare_pairs``, ``prepare_walls``): uint32 copies of the pair
indices, first-index offsets, 1/m and 1/I, and per-wall candidate lists (the balls within
reach of each active wall; the others cannot touch it before the next wall rebuild, are
not visited, and have the zero wall shear history the reference would give them).

Per call: the balls' state is packed row by row (``bs``: position, velocity, spin,
radius, mass, 1/m, 1/I; two cache lines) and is the working state until the end of the
call, when it is written back to the model arrays; the force/torque/|F| per ball and the
linear normal force per pair, which nothing reads during a call, are stored in the last
cycle of a call only (``final``); the strain energy is evaluated once, after it.

Per cycle, one sweep over the balls in index order, block by block (``range_step``):

- the pairs are visited through two sorted lists per block of balls, those in contact at
  the last cycle and the others (``classify``; a pair moves between them, in place, when
  it touches or separates): a loop over all pairs would mispredict the "in contact?"
  branch for about a third of them, which costs more than a contact. The others are only
  tested for a new contact, and not even that while they are too far apart to touch: a
  pair whose gap exceeds what its two balls can have moved since the rebuild (bounded per
  block of balls) waits in a third list, in ascending gap, until that bound reaches it
  (FAR_REL);
- the contacts are processed in batches of ``KB``: geometry gathered into a buffer, the
  law vectorized over the batch (``linear_unbonded``, the branch-free form of
  ``contact.linear_cbond`` for unbonded contacts, same bits; bonded contacts and
  degenerate lanes are redone by ``linear_cbond`` itself), then the forces scattered in
  ascending pair index;
- as soon as the sweep has passed all pairs of a ball (its terms as second ball j all come
  from lower pair indices), its wall contacts and its law of motion follow, while its
  data is still in cache; the rows ahead of the sweep are prefetched, as far ahead as the
  block's pairs reach in memory (``classify``, PF_MARGIN).

The dashpot work is booked to second order as in forces.py: each contact's -F_d . u dt
less its du term (``du_batch``), a quarter of it off at a contact's first step (found where
the pairs apart are tested, and at a wall candidate whose force was 0 at the last step), a
quarter of the dashpot power on at the step that finds it gone, and the call's contacts
opened and closed by ``contacts_dashpot_power``. Only that du term is in the loop over
contacts; the rest is in branches taken once per contact.

Indices into the hot arrays are unsigned (uint32 pair indices, np.uint64 loop positions):
numba emits negative-index wraparound code for every signed index, about 10 % of a cycle.

Determinism. Every ball's force, torque and |F| are summed from 0.0 over its pairs in
ascending pair index, then over its walls in wall order: the order of the reference
loop's scatter. Energies are summed per block of ``BALL_BLOCK`` balls (the pairs of the
balls of a block as first index, the walls and the motion of the balls of the block),
then over blocks in order. None of this depends on the thread count:

- ``advance_serial``: one thread sweeps all balls (``range_step`` over [0, N)).
- ``advance_parallel``: the balls are cut into T ranges of whole blocks; thread t owns the
  pairs whose first ball i is in its range, and its balls. A pair whose second ball j lies
  in a later range ("cross" pair) is computed, in ascending index, by the thread of j's
  range before that range starts (``cross_group``): its contribution to j is scattered
  then (it precedes every other term of j's sum, as its pair index is below all of j's
  own pairs) and kept for i, whose thread waits for it (if it is not done yet) before the
  first block that needs it. Each range then runs ``range_step``, touching no ball outside
  it: the very same code and summation order as the serial sweep. One parallel region per
  window of cycles (``window_parallel``; the threads meet once per cycle through atomic
  counters, and a range not yet taken when a thread is done with its own is done by that
  thread). Since no bit depends on where the cuts are, on which thread does what, nor on
  whether a cycle runs in parallel at all, the schedule adapts to the machine: the cuts
  move every ``Simulation.rebalance_every`` cycles from the measured time of each range
  (``rebalance``), and a window runs serially when the threads measure slower than one
  thread (a vCPU taken by another process; see PROBE_SERIAL).

So any thread count gives the same bits (tests/test_bench.py), and the same trajectory as
the reference loop; only the energy sums are associated differently (per block).

``advance_serial`` and ``advance_parallel`` release the GIL (``nogil``): separate
simulations may run on separate Python threads (benchmarks/corun.py does, to tell what two
threads of one process cost on a machine from what our ranges cost).
"""
import math
import platform

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from .clump import integrate_bodies
from .contact import (ball_ball_stiffness, ball_wall_stiffness, dashpot_coefficients,
                      linear_cbond)
from .forces import (ERR_NONFINITE, ERR_OVERLAP, dashpot_du_term, pair_dashpot_power,
                     wall_dashpot_power)
from .integrate import integrate_walls
from .neighbours import displacement2
from .walls import wall_contact, wall_in_reach

BALL_BLOCK = 128        # balls per energy block (and granule of the threads' ranges)
NX = 14                 # per cross pair: fx fy fz, n x F, ai, aj, |F|, dash, slip, bond, on,
                        # and -F_d . u dt (a contact's first step: forces.py, dashpot work)

# packed ball row, the working state of the balls during a call: x y z, v, w, r, m, 1/m,
# 1/I, mode (0 free, 1 fixed, 2 pebble), and 1/m, 1/I of a ball that moves (0 when fixed:
# forces.dashpot_du_term); 16 doubles, two cache lines
BS_X, BS_V, BS_W, BS_R, BS_M, BS_IM, BS_II, BS_MODE = 0, 3, 6, 9, 10, 11, 12, 13
BS_MIM, BS_MII = 14, 15
NBS = 16

# Threads on a shared machine: a cycle in parallel lasts as long as its slowest range,
# and a thread whose vCPU is taken by another process stalls the cycle for a whole time
# slice (measured: 2-thread W1 down to 0.06x one thread). So advance_parallel times its
# cycles (windows of Simulation.rebalance_every cycles, medians), runs a window serially
# now and then (ever more rarely while the threads win) and whenever the threads are
# slower than that serial window was, and then stays serial for
# 1, 2, 4, ... MAX_SERIAL windows before it tries the threads again; a parallel window
# with SLOW_ABORT cycles slower than two serial ones ends at once. Serial or parallel,
# the bits are the same.
PROBE_SERIAL = 16       # parallel windows between two serial ones, doubled (up to
PROBE_SERIAL_MAX = 1024 # PROBE_SERIAL_MAX) each time the serial one is slower
MAX_SERIAL = 64
SLOW_ABORT = 3          # parallel cycles slower than two serial ones that end a window
# advance_parallel's ``sched`` (carried from call to call): the schedule in 0 - 6 (see
# PROBE_SERIAL), then sums of the time-stamp counter over the calls, what
# Simulation.thread_timing reports: the parallel cycles (count, cycle times, their slowest
# ranges' times, their ranges' summed times, their ranges' count) and the serial ones
# (count, cycle times)
SCHED_PAR = 7
SCHED_SER = 12
SCHED_SIZE = 14

NEED_NONE = 0
NEED_REBUILD = 1        # some ball moved more than skin/2: full neighbour rebuild
NEED_WALLS = 2          # some wall moved more than skin/2: wall candidates only


_X86 = platform.machine().lower() in ("x86_64", "amd64", "i686", "x86")   # (cpu_relax)

PF_CROSS = 16           # cross pairs ahead whose rows cross_group prefetches (W2, two
                        # threads: its serial time -35 %, 16 a little better than 8)
PF_WALL = 32            # wall candidates ahead whose shear history is prefetched
# The sweep prefetches the rows of the balls ahead of it, as far ahead as the second balls
# j of the pairs it is about to gather reach: per block, the largest j - i of its pairs
# (``classify``, in nseg[:, 2]) plus PF_MARGIN. A fixed distance (320 rows) was right for
# W1's order (j - i up to ~200) and left most rows of W2 sorted into slabs of 60 x 60 mm
# (j - i up to ~1200) to demand misses: that ran at 0.8x the speed of W2's tiled file
# order, and at 1.2x with the reach (one thread, A/B in one process).
PF_MARGIN = BALL_BLOCK  # rows beyond the reach: the balls of the next batch of contacts
PF_CAP = 2048           # pairs farther apart are left out of the reach (their rows would
                        # leave the L2 cache before the sweep gets there: a tile border of
                        # W2's file order, the impactor's pebbles at the end)
# Far pairs. Let e_i(t) be how far ball i has moved from its reference position (the last
# rebuild's). A pair apart at a classify (time tc) with gap D - ri - rj stays apart at any
# later t with e_i(t) + e_j(t) < g = D - ri - rj - e_i(tc) - e_j(tc): each ball moved at
# most e(tc) + e(t) since tc. e(t) is bounded per block of balls (``bdisp``, kept by the
# law of motion): for the pairs of block k, by bdisp[k] plus the largest bdisp of the
# blocks their second balls are in (``far_threshold``), so a few fast balls (a rattler,
# the impactor) keep only their own blocks' pairs tested. Such pairs wait in ``flist`` in
# ascending g, untested, and range_step moves those with g at or below the bound into
# ilist at the start of their block; a block whose pairs reach into another thread's range
# takes the bound of all balls, 2 max e(t). The same contacts, so the same bits
# (tests/dem/test_far_pairs.py). A settled packing moves little between rebuilds: W1
# keeps ~70 % of its pairs apart far for thousands of cycles. FAR_REL: a relative margin
# on the gap against the rounding of the distance test (d^2 < (ri + rj)^2).
FAR_REL = 1e-9


@intrinsic
def prefetch(typingctx, arr, row, col):
    """A hint to fetch the cache line of arr[row, col] (C-contiguous 2-D array); it never
    faults, so a row past the end is harmless."""
    if not (isinstance(arr, types.Array) and arr.ndim == 2 and arr.layout == "C"
            and isinstance(row, types.Integer) and isinstance(col, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        shape = cgutils.unpack_tuple(builder, ary.shape)
        i64 = ir.IntType(64)
        r = builder.sext(args[1], i64) if args[1].type.width < 64 else args[1]
        c = builder.sext(args[2], i64) if args[2].type.width < 64 else args[2]
        idx = builder.add(builder.mul(r, shape[1]), c)
        ptr = builder.gep(ary.data, [idx])
        i8p = ir.PointerType(ir.IntType(8))
        fnty = ir.FunctionType(ir.VoidType(), [i8p, ir.IntType(32), ir.IntType(32),
                                                ir.IntType(32)])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        i32 = ir.IntType(32)
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                          ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.void(arr, row, col), codegen


@intrinsic
def cycle_counter(typingctx):
    """The CPU's time-stamp counter (``llvm.readcyclecounter``: rdtsc on x86-64; 0 where
    the target has none: then the threads keep the static schedule). Used only to
    schedule the threads and to report where their time went (Simulation.thread_timing),
    never in results."""
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


# The threads of a window (``window_parallel``) hand work to each other through a small
# int64 array of counters and flags, one cache line each; these four intrinsics are the
# only shared-memory operations, with the orderings LLVM and the CPU must respect.
def _slot_ptr(context, builder, signature, args):
    ary = context.make_array(signature.args[0])(context, builder, args[0])
    return builder.gep(ary.data, [_i64(builder, args[1])])


def _i64(builder, v):
    return builder.sext(v, ir.IntType(64)) if v.type.width < 64 else v


def _int64_slot(arr, idx):
    return (isinstance(arr, types.Array) and arr.ndim == 1 and arr.dtype == types.int64
            and isinstance(idx, types.Integer))


@intrinsic
def atomic_add(typingctx, arr, idx, val):
    """arr[idx] += val atomically (sequentially consistent); returns the old value."""
    if not (_int64_slot(arr, idx) and isinstance(val, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        ptr = _slot_ptr(context, builder, signature, args)
        return builder.atomic_rmw("add", ptr, _i64(builder, args[2]), "seq_cst")

    return types.int64(arr, idx, val), codegen


@intrinsic
def atomic_cas(typingctx, arr, idx, expected, val):
    """arr[idx] = val if arr[idx] == expected, atomically (sequentially consistent);
    returns whether it was stored."""
    if not (_int64_slot(arr, idx) and isinstance(expected, types.Integer)
            and isinstance(val, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        ptr = _slot_ptr(context, builder, signature, args)
        res = builder.cmpxchg(ptr, _i64(builder, args[2]), _i64(builder, args[3]), "seq_cst",
                              "seq_cst")
        return builder.extract_value(res, 1)

    return types.boolean(arr, idx, expected, val), codegen


@intrinsic
def atomic_load(typingctx, arr, idx):
    """arr[idx], an acquire load: what the thread that stored it wrote before is seen."""
    if not _int64_slot(arr, idx):
        return None

    def codegen(context, builder, signature, args):
        return builder.load_atomic(_slot_ptr(context, builder, signature, args), "acquire", 8)

    return types.int64(arr, idx), codegen


@intrinsic
def atomic_store(typingctx, arr, idx, val):
    """arr[idx] = val, a release store (pairs with atomic_load)."""
    if not (_int64_slot(arr, idx) and isinstance(val, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        ptr = _slot_ptr(context, builder, signature, args)
        builder.store_atomic(_i64(builder, args[2]), ptr, "release", 8)
        return context.get_dummy_value()

    return types.void(arr, idx, val), codegen


@intrinsic
def cpu_relax(typingctx):
    """The spin-wait hint (x86 ``pause``: the waiting core yields its pipeline, and leaves
    the loop without a memory-order mis-speculation); nothing on other CPUs."""
    def codegen(context, builder, signature, args):
        if _X86:
            fn = cgutils.get_or_insert_function(builder.module,
                                                ir.FunctionType(ir.VoidType(), []),
                                                "llvm.x86.sse2.pause")
            builder.call(fn, [])
        return context.get_dummy_value()

    return types.void(), codegen



@njit(cache=True)
def pair_state_power(dx, dy, dz, ri, rj, mi, mj, vix, viy, viz, wix, wiy, wiz, vjx, vjy, vjz,
                     wjx, wjy, wjz, fsx, fsy, fsz, bonded, lp, fric, dp_mode, tenf, shearf,
                     shear_limited, dt):
    """forces.pair_dashpot_power, out of line: a rare branch of the loops (inlined, its code
    made them slower)."""
    return pair_dashpot_power(dx, dy, dz, ri, rj, mi, mj, vix, viy, viz, wix, wiy, wiz, vjx,
                              vjy, vjz, wjx, wjy, wjz, fsx, fsy, fsz, bonded, lp, fric, dp_mode,
                              tenf, shearf, shear_limited, dt)


@njit(cache=True)
def pair_power_call(dx, dy, dz, ri, rj, mi, mj, vix, viy, viz, wix, wiy, wiz, vjx, vjy, vjz,
                    wjx, wjy, wjz, lp, fric, dp_mode, tenf, shearf, shear_limited, dt):
    """pair_state_power of an unbonded pair without shear history (one that separated)."""
    return pair_dashpot_power(dx, dy, dz, ri, rj, mi, mj, vix, viy, viz, wix, wiy, wiz, vjx,
                              vjy, vjz, wjx, wjy, wjz, 0.0, 0.0, 0.0, 0, lp, fric, dp_mode,
                              tenf, shearf, shear_limited, dt)


@njit(cache=True)
def wall_power_call(overlap, nx, ny, nz, r, vx, vy, vz, wx, wy, wz, wvx, wvy, wvz, kn, ks, cn,
                    cs, fric, dp_mode, dt):
    """forces.wall_dashpot_power, out of line (as pair_power_call)."""
    return wall_dashpot_power(overlap, nx, ny, nz, r, vx, vy, vz, wx, wy, wz, wvx, wvy, wvz,
                              kn, ks, cn, cs, fric, dp_mode, dt)

# ---------------------------------------------------------------- set-up (per rebuild)
@njit(cache=True)
def prepare_pairs(pair_i, pair_j, mass, inertia, n_balls, pi, pj, iptr, inv):
    """Fill pi, pj (uint32 copies of the pair indices), iptr (N+1: the pairs of first index
    b are iptr[b]:iptr[b+1]) and inv (N, 2) = 1/m, 1/I. Returns False when the pairs are
    not sorted by (i, j) with i < j < N. (The caller allocates: numpy's large arrays get
    transparent huge pages, numba's do not.)
    """
    npair = pair_i.shape[0]
    iptr[:] = 0
    ok = n_balls < 2 ** 31
    for p in range(npair):
        i = pair_i[p]
        j = pair_j[p]
        if i >= j or i < 0 or j >= n_balls:
            ok = False
            break
        if p > 0 and (pair_i[p - 1] > i or (pair_i[p - 1] == i and pair_j[p - 1] >= j)):
            ok = False
            break
        pi[p] = i
        pj[p] = j
        iptr[i + 1] += 1
    for b in range(n_balls):
        iptr[b + 1] += iptr[b]
    for b in range(n_balls):                # (pebbles have no inertia of their own)
        inv[b, 0] = 1.0 / mass[b] if mass[b] != 0.0 else np.inf
        inv[b, 1] = 1.0 / inertia[b] if inertia[b] != 0.0 else np.inf
    return ok


@njit(cache=True, inline="always")
def pair_constants(ri, rj, mi, mj, lp):
    """kn, ks, cn, cs of a ball pair, by the expressions of forces.pair_forces.
    lp = (emod, ks_over_kn, kn_const, ks_const, beta_n, beta_s, gamma_n)."""
    kn, ks = ball_ball_stiffness(ri, rj, lp[0], lp[1], lp[2], lp[3])
    mc = mi * mj / (mi + mj)
    cn, cs = dashpot_coefficients(mc, kn, ks, lp[4], lp[5], lp[6])
    return kn, ks, cn, cs


@njit(cache=True)
def pack_balls(pos, vel, angvel, radius, mass, inv, fixed, body, bs):
    """The balls' packed rows from the model arrays (start of a call)."""
    for b in range(pos.shape[0]):
        for k in range(3):
            bs[b, BS_X + k] = pos[b, k]
            bs[b, BS_V + k] = vel[b, k]
            bs[b, BS_W + k] = angvel[b, k]
        bs[b, BS_R] = radius[b]
        bs[b, BS_M] = mass[b]
        bs[b, BS_IM] = inv[b, 0]
        bs[b, BS_II] = inv[b, 1]
        bs[b, BS_MODE] = 2.0 if body[b] >= 0 else (1.0 if fixed[b] else 0.0)
        bs[b, BS_MIM] = 0.0 if fixed[b] else inv[b, 0]
        bs[b, BS_MII] = 0.0 if fixed[b] else inv[b, 1]


@njit(cache=True)
def unpack_balls(bs, pos, vel, angvel):
    """Positions, velocities and spins back into the model arrays (end of a call)."""
    for b in range(pos.shape[0]):
        for k in range(3):
            pos[b, k] = bs[b, BS_X + k]
            vel[b, k] = bs[b, BS_V + k]
            angvel[b, k] = bs[b, BS_W + k]


@njit(cache=True)
def prepare_walls(wkind, wpoint, wdir, wradius, wextent, wmass, wactive, pos, radius, mass,
                  wshear, reach, emod, ks_over_kn, beta_n, beta_s, kn_const, ks_const, gamma_n):
    """Ball-wall candidates within ``reach`` (gap < reach) of the active walls.

    Returns (bw_ptr (N+1), bw_w (C): the candidate walls of ball b, ascending, are
    bw_w[bw_ptr[b]:bw_ptr[b+1]]; wk (C, 4) = kn, ks, cn, cs; wc_ptr (W+1), wc_idx (C): the
    candidates of wall w in ascending ball order; wc_ball (C)). The shear history of every
    other (ball, active wall) is set to zero.
    """
    n = pos.shape[0]
    nw = wkind.shape[0]
    bw_ptr = np.zeros(n + 1, np.int64)
    for sweep in range(2):
        if sweep == 1:
            for b in range(n):
                bw_ptr[b + 1] += bw_ptr[b]
            ncand = bw_ptr[n]
            bw_w = np.empty(ncand, np.uint32)
            wc_ball = np.empty(ncand, np.uint32)
            wk = np.empty((ncand, 4))
            wcount = np.zeros(nw + 1, np.int64)
        for b in range(n):
            c = bw_ptr[b]
            for w in range(nw):
                if not wactive[w]:
                    continue
                inside = wall_in_reach(wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2],
                                       wdir[w, 0], wdir[w, 1], wdir[w, 2], wradius[w],
                                       wextent[w, 0], wextent[w, 1], pos[b, 0], pos[b, 1],
                                       pos[b, 2], radius[b], reach)
                if not inside:
                    if sweep == 1:
                        wshear[b, w, 0] = 0.0
                        wshear[b, w, 1] = 0.0
                        wshear[b, w, 2] = 0.0
                    continue
                if sweep == 0:
                    bw_ptr[b + 1] += 1
                else:
                    bw_w[c] = w
                    wc_ball[c] = b
                    kn, ks = ball_wall_stiffness(radius[b], emod, ks_over_kn, kn_const,
                                                 ks_const)
                    mc = mass[b] if wmass[w] <= 0.0 else mass[b] * wmass[w] / (mass[b]
                                                                               + wmass[w])
                    cn, cs = dashpot_coefficients(mc, kn, ks, beta_n, beta_s, gamma_n)
                    wk[c, 0] = kn
                    wk[c, 1] = ks
                    wk[c, 2] = cn
                    wk[c, 3] = cs
                    wcount[w + 1] += 1
                    c += 1
    wc_ptr = np.zeros(nw + 1, np.int64)
    for w in range(nw):
        wc_ptr[w + 1] = wc_ptr[w] + wcount[w + 1]
    wc_idx = np.empty(ncand, np.int64)
    fill = wc_ptr[:nw].copy()
    for c in range(ncand):                 # ascending c = ascending ball
        w = bw_w[c]
        wc_idx[fill[w]] = c
        fill[w] += 1
    return bw_ptr, bw_w, wk, wc_ptr, wc_idx, wc_ball


@njit(cache=True)
def block_displacements(bs, pos_ref, bdisp):
    """bdisp[k]: the largest displacement of a ball of block k from its reference position
    (the last rebuild's); returns the largest squared displacement of any ball."""
    bdisp[:] = 0.0
    d2max = 0.0
    for b in range(bs.shape[0]):
        d2 = displacement2(bs, pos_ref, b)
        d2max = max(d2max, d2)
        blk = b // BALL_BLOCK
        bdisp[blk] = max(bdisp[blk], math.sqrt(d2))
    return d2max


@njit(cache=True, inline="always")
def far_threshold(blk, nseg, bdisp):
    """What the balls of block blk and of their partners' blocks (up to nseg[blk, 5]) may
    have moved, together, since the rebuild: the far pairs of block blk with a gap above it
    cannot touch (FAR_REL)."""
    m = bdisp[blk]
    for c in range(blk + 1, nseg[blk, 5] + 1):
        m = max(m, bdisp[c])
    return bdisp[blk] + m


@njit(cache=True)
def classify(pair_i, pair_j, pair_shear, pair_fn, pair_bonded, bs, pos_ref, iptr, alist, ilist,
             flist, fgap, bdisp, nseg):
    """Sort the pairs into touching-or-bonded (``alist``), apart (``ilist``) and far apart
    (``flist``) at the current positions, per block of balls: the pairs of block k (first
    ball in it) occupy [s0, s1) = [iptr[k * BALL_BLOCK], iptr[(k + 1) * BALL_BLOCK]) of the
    three arrays, the first nseg[k, 0] of alist's segment and the first nseg[k, 1] of
    ilist's, ascending; nseg[k, 2] is how far ahead of its balls the sweep prefetches (see
    PF_MARGIN); flist's segment holds nseg[k, 4] far pairs in ascending ``fgap``, of which
    the first nseg[k, 3] have since been moved to ilist; nseg[k, 5] is the last block of
    the second balls of its pairs (see FAR_REL). Fills bdisp (block_displacements).
    The history of a pair apart is forgotten, as the reference does."""
    nb = bs.shape[0]
    block_displacements(bs, pos_ref, bdisp)
    for blk in range(nseg.shape[0]):
        s0 = iptr[blk * BALL_BLOCK]
        s1 = iptr[min(nb, (blk + 1) * BALL_BLOCK)]
        jmax = blk * BALL_BLOCK
        for p in range(s0, s1):
            jmax = max(jmax, np.int64(pair_j[p]))
        nseg[blk, 5] = jmax // BALL_BLOCK
        thr = far_threshold(blk, nseg, bdisp)
        na = 0
        ni = 0
        nf = 0
        reach = 0
        for p in range(s0, s1):
            i = pair_i[p]
            j = pair_j[p]
            if j - i <= PF_CAP and j - i > reach:
                reach = j - i
            dx = bs[j, 0] - bs[i, 0]
            dy = bs[j, 1] - bs[i, 1]
            dz = bs[j, 2] - bs[i, 2]
            rsum = bs[i, BS_R] + bs[j, BS_R]
            d2 = dx * dx + dy * dy + dz * dz
            if pair_bonded[p] != 0 or d2 < rsum * rsum:
                alist[s0 + na] = np.uint32(p)
                na += 1
                continue
            pair_shear[p, 0] = 0.0
            pair_shear[p, 1] = 0.0
            pair_shear[p, 2] = 0.0
            pair_fn[p] = 0.0
            # the gap less what both balls have moved since the rebuild (FAR_REL)
            ei = math.sqrt(displacement2(bs, pos_ref, i))
            ej = math.sqrt(displacement2(bs, pos_ref, j))
            g = math.sqrt(d2) - rsum * (1.0 + FAR_REL) - ei - ej
            if g > thr:
                flist[s0 + nf] = np.uint32(p)
                fgap[s0 + nf] = g
                nf += 1
            else:
                ilist[s0 + ni] = np.uint32(p)
                ni += 1
        if nf > 1:
            # ascending gap: the sweep moves them to ilist from the front (range_step)
            order = np.argsort(fgap[s0:s0 + nf])
            fp = flist[s0:s0 + nf].copy()
            fg = fgap[s0:s0 + nf].copy()
            for q in range(nf):
                flist[s0 + q] = fp[order[q]]
                fgap[s0 + q] = fg[order[q]]
        nseg[blk, 0] = na
        nseg[blk, 1] = ni
        nseg[blk, 2] = reach
        nseg[blk, 3] = 0
        nseg[blk, 4] = nf
    # the larger of a block's reach and the next one's: the rows are prefetched one by one
    # as the sweep moves, so a jump up from one block to the next leaves rows out
    for blk in range(nseg.shape[0]):
        nxt = nseg[blk + 1, 2] if blk + 1 < nseg.shape[0] else 0
        nseg[blk, 2] = max(nseg[blk, 2], nxt) + PF_MARGIN


@njit(cache=True)
def thread_bounds(iptr, bw_ptr, n_balls, nthreads):
    """Ball ranges of whole blocks, about equal in work: pairs (as first ball), balls and
    wall candidates, weighted by their measured costs (2 : 1 : 3)."""
    nbb = (n_balls + BALL_BLOCK - 1) // BALL_BLOCK
    t_eff = max(1, min(nthreads, nbb))
    bounds = np.zeros(t_eff + 1, np.int64)
    total = 2 * iptr[n_balls] + n_balls + 3 * bw_ptr[n_balls]
    t = 1
    for blk in range(1, nbb):
        b = blk * BALL_BLOCK
        if t < t_eff and 2 * iptr[b] + b + 3 * bw_ptr[b] >= t * total / t_eff:
            bounds[t] = b
            t += 1
    while t <= t_eff:
        bounds[t] = n_balls
        t += 1
    return bounds


@njit(cache=True)
def rebalance(bounds, tcyc, iptr, bw_ptr, n_balls):
    """(changed, new ball ranges) from the measured time of each range (``tcyc``: cycles
    per range, over the last cycles).

    The time of range t is modelled as its work (the weights of ``thread_bounds``) times a
    rate r_t (the median of its cycles over its work: robust against a thread descheduled
    for a few cycles). Each block's cost is its work times the rate of the range it is in;
    the new cuts split the summed cost evenly, moved half way from the old cuts (damped:
    the rate is partly the thread's, not the blocks'). Results do not depend on the cuts
    (see the module docstring), so this only changes which thread does what.
    """
    nt = bounds.shape[0] - 1
    nbb = (n_balls + BALL_BLOCK - 1) // BALL_BLOCK
    rate = np.empty(nt)
    for t in range(nt):
        lo = bounds[t]
        hi = bounds[t + 1]
        work = 2 * (iptr[hi] - iptr[lo]) + (hi - lo) + 3 * (bw_ptr[hi] - bw_ptr[lo])
        med = np.median(tcyc[:, t].astype(np.float64))
        if med <= 0.0 or work <= 0:
            return False, bounds                    # no counter, or an empty range
        rate[t] = med / work
    cost = np.zeros(nbb + 1)                        # cumulative estimated cost per block
    t = 0
    for blk in range(nbb):
        b0 = blk * BALL_BLOCK
        b1 = min(n_balls, b0 + BALL_BLOCK)
        while b0 >= bounds[t + 1]:
            t += 1
        work = 2 * (iptr[b1] - iptr[b0]) + (b1 - b0) + 3 * (bw_ptr[b1] - bw_ptr[b0])
        cost[blk + 1] = cost[blk] + work * rate[t]
    new = bounds.copy()
    changed = False
    blk = 0
    for t in range(1, nt):
        target = t * cost[nbb] / nt
        while blk < nbb and cost[blk + 1] <= target:
            blk += 1
        if blk < nbb and target - cost[blk] > cost[blk + 1] - target:
            blk += 1                                # the nearer block edge
        old = bounds[t] // BALL_BLOCK
        cut = old + (blk - old + 1) // 2 if blk >= old else old - (old - blk + 1) // 2
        cut = min(max(cut, (new[t - 1] + BALL_BLOCK - 1) // BALL_BLOCK + 1), nbb - (nt - t))
        new[t] = min(n_balls, cut * BALL_BLOCK)
        if new[t] != bounds[t]:
            changed = True
    return changed, new


@njit(cache=True)
def cross_pairs(pair_i, pair_j, bounds):
    """Pairs whose second ball lies beyond the range of their first ball, ascending."""
    npair = pair_i.shape[0]
    flag = np.zeros(npair, np.uint8)
    t = 0
    n = 0
    for p in range(npair):
        i = pair_i[p]
        while i >= bounds[t + 1]:
            t += 1
        if pair_j[p] >= bounds[t + 1]:
            flag[p] = 1
            n += 1
    out = np.empty(n, np.int64)
    n = 0
    for p in range(npair):
        if flag[p]:
            out[n] = p
            n += 1
    return out


@njit(cache=True)
def cross_groups(xlist, pair_j, bounds):
    """The cross pairs grouped by the range of their second ball j: positions into xlist,
    ascending within each group (xg), and each group's start (xgptr, per range; range 0's
    group is empty)."""
    nt = bounds.shape[0] - 1
    nxp = xlist.shape[0]
    grp = np.empty(nxp, np.int64)
    xgptr = np.zeros(nt + 1, np.int64)
    for k in range(nxp):
        j = pair_j[xlist[k]]
        t = 0
        while j >= bounds[t + 1]:
            t += 1
        grp[k] = t
        xgptr[t + 1] += 1
    for t in range(nt):
        xgptr[t + 1] += xgptr[t]
    fill = xgptr[:nt].copy()
    xg = np.empty(nxp, np.int64)
    for k in range(nxp):
        xg[fill[grp[k]]] = k
        fill[grp[k]] += 1
    return xg, xgptr


# ---------------------------------------------------------------- the law, in batches
# A batch buffer holds KB contacts: field f of contact k at buf[f * KS + k] (one array, so
# that LLVM sees no possible aliasing and vectorizes the loops over a batch). 128 rather
# than 32: fewer, longer vector loops and fewer hand-overs from the pairs to the walls and
# the law of motion (one-thread W1 +7.8 %, W2 +7 %, A/B on the AMD EPYC guest; 64 and 256
# measured +4.3 % and +4.7 %).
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


@njit(cache=True, inline="always")
def linear_unbonded(nx, ny, nz, overlap, vrx, vry, vrz, fsx, fsy, fsz, kn, ks, cn, cs, fric,
                    dp_mode, dt):
    """``contact.linear_cbond`` for an unbonded contact whose linear normal force
    kn * overlap is > 0, written with selects instead of branches (so that a loop over
    contacts vectorizes): the same operations on the same operands, so the same bits
    (tests/test_bench.py checks it). Returns (fn, fs, f_dash_n, f_dash_s, d_slip)."""
    vn = vrx * nx + vry * ny + vrz * nz
    vtx = vrx - vn * nx
    vty = vry - vn * ny
    vtz = vrz - vn * nz
    # rotate_shear
    fsn = fsx * nx + fsy * ny + fsz * nz
    px = fsx - fsn * nx
    py = fsy - fsn * ny
    pz = fsz - fsn * nz
    old2 = fsx * fsx + fsy * fsy + fsz * fsz
    new2 = px * px + py * py + pz * pz
    rot = (new2 > 0.0) & (old2 > new2)
    sc = math.sqrt(old2 / new2)
    px = px * sc if rot else px
    py = py * sc if rot else py
    pz = pz * sc if rot else pz
    fn = kn * overlap
    tx = px - ks * vtx * dt
    ty = py - ks * vty * dt
    tz = pz - ks * vtz * dt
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


@njit(cache=True, error_model="numpy")
def law_batch(n, buf, dp_mode, dt):
    """The law over the n contacts of a batch whose geometry is in the buffer (walls):
    ``linear_unbonded``, the total force F on piece 2, n x F, the energy terms, and
    O_FLAG = FLAG_FALLBACK where kn * overlap <= 0 (the caller redoes those lanes)."""
    for k in range(n):
        nx = buf[F_NX * KS + k]
        ny = buf[F_NY * KS + k]
        nz = buf[F_NZ * KS + k]
        overlap = buf[F_OV * KS + k]
        vrx = buf[F_VX * KS + k]
        vry = buf[F_VY * KS + k]
        vrz = buf[F_VZ * KS + k]
        kn = buf[F_KN * KS + k]
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, d_slip = linear_unbonded(
            nx, ny, nz, overlap, vrx, vry, vrz, buf[F_SX * KS + k], buf[F_SY * KS + k],
            buf[F_SZ * KS + k], kn, buf[F_KS * KS + k], buf[F_CN * KS + k],
            buf[F_CS * KS + k], buf[F_FR * KS + k], dp_mode, dt)
        fx = (fn + fdn) * nx + fsx + fdx
        fy = (fn + fdn) * ny + fsy + fdy
        fz = (fn + fdn) * nz + fsz + fdz
        buf[O_FX * KS + k] = fx
        buf[O_FY * KS + k] = fy
        buf[O_FZ * KS + k] = fz
        buf[O_CX * KS + k] = ny * fz - nz * fy           # n x F
        buf[O_CY * KS + k] = nz * fx - nx * fz
        buf[O_CZ * KS + k] = nx * fy - ny * fx
        buf[O_SX * KS + k] = fsx
        buf[O_SY * KS + k] = fsy
        buf[O_SZ * KS + k] = fsz
        buf[O_FN * KS + k] = fn
        vn = vrx * nx + vry * ny + vrz * nz
        buf[O_DASH * KS + k] = -(fdn * vn + fdx * vrx + fdy * vry + fdz * vrz) * dt
        buf[O_SLIP * KS + k] = d_slip
        buf[O_BOND * KS + k] = 0.0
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
def pair_constants_batch(n, buf, fric, lp):
    """kn, ks, cn, cs and the friction of the n ball-ball contacts of a batch, from their
    radii and masses in the buffer: ``pair_constants`` as selects (a loop that vectorizes).
    lp = (emod, ks_over_kn, kn_const, ks_const, beta_n, beta_s, gamma_n).

    With constant stiffnesses and no critical-damping dashpots (beta_n = beta_s = 0, the
    benchmark workloads' law) the terms 2 * 0 * sqrt(m_c k) are exactly zero and are not
    formed: the same bits, two square roots and a division fewer per contact."""
    emod = lp[0]
    ks_over_kn = lp[1]
    kn_const = lp[2]
    ks_const = lp[3]
    beta_n = lp[4]
    beta_s = lp[5]
    gamma_n = lp[6]
    const = kn_const > 0.0
    if const and beta_n == 0.0 and beta_s == 0.0:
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
        ri = buf[R_RI * KS + k]
        rj = buf[R_RJ * KS + k]
        rbar = min(ri, rj)
        kd = math.pi * rbar * rbar * emod / (ri + rj)
        kn = kn_const if const else kd
        ks = ks_const if const else kd * ks_over_kn
        mi = buf[R_MI * KS + k]
        mj = buf[R_MJ * KS + k]
        mc = mi * mj / (mi + mj)
        buf[F_KN * KS + k] = kn
        buf[F_KS * KS + k] = ks
        buf[F_CN * KS + k] = 2.0 * beta_n * math.sqrt(mc * kn) + mc * gamma_n
        buf[F_CS * KS + k] = 2.0 * beta_s * math.sqrt(mc * ks)
        buf[F_FR * KS + k] = fric


@njit(cache=True, error_model="numpy")
def pair_law_batch(n, buf, fric, dp_mode, dt, lp):
    """``law_batch`` for ball-ball contacts: their constants first (``pair_constants_batch``,
    kept in the buffer for the fallback lanes)."""
    pair_constants_batch(n, buf, fric, lp)
    law_batch(n, buf, dp_mode, dt)


@njit(cache=True, error_model="numpy")
def law_fallback(k, buf, bonded, tenf, shearf, shear_limited, dp_mode, dt):
    """Lane k again with the full ``contact.linear_cbond`` (bonded contacts, kn * overlap
    <= 0); returns the new bond flag."""
    nx = buf[F_NX * KS + k]
    ny = buf[F_NY * KS + k]
    nz = buf[F_NZ * KS + k]
    vrx = buf[F_VX * KS + k]
    vry = buf[F_VY * KS + k]
    vrz = buf[F_VZ * KS + k]
    fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
        nx, ny, nz, buf[F_OV * KS + k], vrx, vry, vrz, buf[F_SX * KS + k], buf[F_SY * KS + k],
        buf[F_SZ * KS + k], bonded, buf[F_KN * KS + k], buf[F_KS * KS + k],
        buf[F_CN * KS + k], buf[F_CS * KS + k], buf[F_FR * KS + k], dp_mode, tenf, shearf,
        shear_limited, dt)
    fx = (fn + fdn) * nx + fsx + fdx
    fy = (fn + fdn) * ny + fsy + fdy
    fz = (fn + fdn) * nz + fsz + fdz
    buf[O_FX * KS + k] = fx
    buf[O_FY * KS + k] = fy
    buf[O_FZ * KS + k] = fz
    buf[O_CX * KS + k] = ny * fz - nz * fy
    buf[O_CY * KS + k] = nz * fx - nx * fz
    buf[O_CZ * KS + k] = nx * fy - ny * fx
    buf[O_SX * KS + k] = fsx
    buf[O_SY * KS + k] = fsy
    buf[O_SZ * KS + k] = fsz
    buf[O_FN * KS + k] = fn
    vn = vrx * nx + vry * ny + vrz * nz
    buf[O_DASH * KS + k] = -(fdn * vn + fdx * vrx + fdy * vry + fdz * vrz) * dt
    buf[O_SLIP * KS + k] = d_slip
    buf[O_BOND * KS + k] = d_bond
    return bnew


# ---------------------------------------------------------------- the contact loops
@njit(cache=True)
def cross_group(xlist, xg, g0, g1, xbuf, pair_i, pair_j, pair_shear, pair_fn, pair_bonded,
                lp, bs, fric, dp_mode, tenf, shearf, shear_limited, dt, mof, acc, final):
    """The cross pairs xlist[xg[g0:g1]] (one range's group: their second balls j are in
    that range), in ascending index: the law (as forces.pair_forces), the contribution to j
    scattered into acc, the rest kept in xbuf for i's range. Returns the first pair with an
    overlap error, or -1."""
    for kk in range(g0, g1):
        k = xg[kk]
        if kk + PF_CROSS < g1:
            # the rows of a pair ahead: these pairs straddle the ranges and, in a packing
            # whose order has jumps (W2's tiles), their balls are seldom in cache
            q = xlist[xg[kk + PF_CROSS]]
            qi = pair_i[q]
            qj = pair_j[q]
            prefetch(bs, qi, 0)
            prefetch(bs, qi, 8)
            prefetch(bs, qj, 0)
            prefetch(bs, qj, 8)
            prefetch(acc, qj, 0)
            prefetch(pair_shear, q, 0)
        p = xlist[k]
        i = pair_i[p]
        j = pair_j[p]
        dx = bs[j, 0] - bs[i, 0]
        dy = bs[j, 1] - bs[i, 1]
        dz = bs[j, 2] - bs[i, 2]
        ri = bs[i, BS_R]
        rj = bs[j, BS_R]
        rsum = ri + rj
        d2 = dx * dx + dy * dy + dz * dz
        bonded = pair_bonded[p]
        if bonded == 0 and d2 >= rsum * rsum:
            pair_shear[p, 0] = 0.0
            pair_shear[p, 1] = 0.0
            pair_shear[p, 2] = 0.0
            pair_fn[p] = 0.0
            for c in range(NX):
                xbuf[k, c] = 0.0
            # the closing quarter, for i's range should the pair have been in contact at the
            # last step (only that range knows; a bond broken then may leave a gap)
            xbuf[k, 9] = 0.25 * dt * pair_power_call(
                dx, dy, dz, ri, rj, bs[i, BS_M], bs[j, BS_M], bs[i, 3], bs[i, 4], bs[i, 5],
                bs[i, 6], bs[i, 7], bs[i, 8], bs[j, 3], bs[j, 4], bs[j, 5], bs[j, 6], bs[j, 7],
                bs[j, 8], lp, fric, dp_mode, tenf, shearf, shear_limited, dt)
            continue
        d = math.sqrt(d2)
        overlap = rsum - d
        if overlap > mof * min(ri, rj) or d == 0.0:
            return p
        nx = dx / d
        ny = dy / d
        nz = dz / d
        ai = ri - 0.5 * overlap
        aj = rj - 0.5 * overlap
        vix = bs[i, 3] + ai * (bs[i, 7] * nz - bs[i, 8] * ny)
        viy = bs[i, 4] + ai * (bs[i, 8] * nx - bs[i, 6] * nz)
        viz = bs[i, 5] + ai * (bs[i, 6] * ny - bs[i, 7] * nx)
        vjx = bs[j, 3] - aj * (bs[j, 7] * nz - bs[j, 8] * ny)
        vjy = bs[j, 4] - aj * (bs[j, 8] * nx - bs[j, 6] * nz)
        vjz = bs[j, 5] - aj * (bs[j, 6] * ny - bs[j, 7] * nx)
        kn, ks, cn, cs = pair_constants(ri, rj, bs[i, BS_M], bs[j, BS_M], lp)
        vrx = vjx - vix
        vry = vjy - viy
        vrz = vjz - viz
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
            nx, ny, nz, overlap, vrx, vry, vrz, pair_shear[p, 0], pair_shear[p, 1],
            pair_shear[p, 2], bonded, kn, ks, cn, cs, fric, dp_mode, tenf, shearf,
            shear_limited, dt)
        pair_shear[p, 0] = fsx
        pair_shear[p, 1] = fsy
        pair_shear[p, 2] = fsz
        pair_fn[p] = fn
        pair_bonded[p] = bnew
        fx = (fn + fdn) * nx + fsx + fdx
        fy = (fn + fdn) * ny + fsy + fdy
        fz = (fn + fdn) * nz + fsz + fdz
        cx = ny * fz - nz * fy
        cy = nz * fx - nx * fz
        cz = nx * fy - ny * fx
        fm = math.sqrt(fx * fx + fy * fy + fz * fz) if final else 0.0
        acc[j, 0] += fx
        acc[j, 1] += fy
        acc[j, 2] += fz
        acc[j, 3] -= aj * cx
        acc[j, 4] -= aj * cy
        acc[j, 5] -= aj * cz
        acc[j, 6] += fm
        vn = vrx * nx + vry * ny + vrz * nz
        e_dash = -(fdn * vn + fdx * vrx + fdy * vry + fdz * vrz) * dt
        im = bs[i, BS_MIM] + bs[j, BS_MIM]
        ir = ai * ai * bs[i, BS_MII] + aj * aj * bs[j, BS_MII]
        xbuf[k, 0] = fx
        xbuf[k, 1] = fy
        xbuf[k, 2] = fz
        xbuf[k, 3] = cx
        xbuf[k, 4] = cy
        xbuf[k, 5] = cz
        xbuf[k, 6] = ai
        xbuf[k, 7] = aj
        xbuf[k, 8] = fm
        xbuf[k, 9] = e_dash - dashpot_du_term(fx, fy, fz, nx, ny, nz, im, ir, cn, cs, dt)
        xbuf[k, 10] = d_slip
        xbuf[k, 11] = d_bond
        xbuf[k, 12] = 1.0
        xbuf[k, 13] = e_dash
    return -1


@njit(cache=True)
def merge_back(dst, s0, n, src, a0, a1):
    """Merge the ascending src[a0:a1] into the ascending dst[s0:s0 + n], from the back, in
    place: dst[s0:s0 + n + a1 - a0] ascending (dst has room)."""
    qi = s0 + n - 1
    qg = a1 - 1
    m = s0 + n + a1 - a0 - 1
    while qg >= a0:
        if qi >= s0 and dst[qi] > src[qg]:
            dst[m] = dst[qi]
            qi -= 1
        else:
            dst[m] = src[qg]
            qg -= 1
        m -= 1


@njit(cache=True)
def range_step(lo, hi, xhi, final, d2now, pair_i, pair_j, pair_shear, pair_fn, pair_bonded, lp,
               iptr, nseg, alist, ilist, flist, fgap, bdisp, lbuf, nwbuf, gbuf, xlist, xbuf, acc,
               pe, be, bs, pos, vel, angvel, force, torque, fmag, radius, mass, inv, fixed, body,
               pos_ref, bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius, wextent,
               wvel, wmass, wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited, gravity,
               local_damping, dt, mof):
    """One cycle of the balls lo <= b < hi and of the pairs whose first ball is among them
    (pairs to balls at or beyond xhi, the end of the thread's range, taken from xbuf; lo and
    hi at block edges, or hi = N): new contacts among the pairs apart, the pairs
    in contact (as forces.pair_forces), the walls (as forces.wall_forces), the law of
    motion (as integrate.integrate_balls). Touches no ball outside [lo, hi).
    d2now: the largest squared displacement of a ball since the last rebuild, at the start
    of the cycle; bdisp: the largest displacement per block (the far pairs that could touch
    by now are tested again, see FAR_REL; the law of motion updates bdisp).

    Energies go to pe[block] (pairs: dash, slip, bond) and be[block] (walls: dash, slip,
    bond, work; balls: local damping, gravity, fixed supports).
    The block's pair lists are updated in place (see ``classify``).
    Returns (pairs that changed list, max squared displacement since the last rebuild,
    err code, err ball / pair i, err other).
    """
    if hi <= lo:
        return 0, 0.0, 0, 0, 0
    blk0 = lo // BALL_BLOCK
    blk1 = (hi + BALL_BLOCK - 1) // BALL_BLOCK
    for blk in range(blk0, blk1):
        for c in range(4):
            pe[blk, c] = 0.0
        for c in range(7):
            be[blk, c] = 0.0
    changes = 0
    thr_all = 2.0 * math.sqrt(d2now)               # (FAR_REL: the bound for every pair)
    buf = np.zeros(NF * KS)
    typ = np.zeros(KB, np.int64)
    ge = np.zeros(KB)                              # a lane's closing quarter (forces.py)
    shear_p = lp[5] != 0.0                         # pairs' shear dashpots (du_batch)
    wsh2 = wshear.reshape((wshear.shape[0], wshear.shape[1] * 3))   # (for prefetch)
    # ---- the sweep, block by block of balls. New contacts among the block's pairs apart
    # at the last cycle, merged into its list of pairs in contact. Then those pairs in
    # ascending index, in batches of KB: (A) geometry into the buffer, (B) the law,
    # vectorized, lanes it flags (or bonded) redone by the full law, (C) stores and sums in
    # ascending pair index. After each batch, the balls whose pairs are all done (those
    # below the first ball of the next batch: their terms as j come from lower pair
    # indices) get their walls, in wall order, and their law of motion, while their data
    # is still in cache.
    cur = -1                                       # block of the running pair energies
    ld = 0.0
    ls = 0.0
    lb = 0.0
    cwb = -1                                       # ... of the running wall energies
    wd = 0.0
    wsl = 0.0
    wb = 0.0
    ww = 0.0
    cmb = -1                                       # ... of the running motion energies
    e_local = 0.0
    e_grav = 0.0
    e_fixed = 0.0
    bd2 = 0.0                                      # ... and of the block's displacement
    d2max = 0.0
    ecode = 0
    eball = 0
    x0 = np.searchsorted(xlist, iptr[lo])
    xp = x0                                        # cross pairs, for the pairs in contact
    xq = x0                                        # ... and for the pairs apart
    nxt = lo                                       # first ball not yet moved
    for blk in range(blk0, blk1):
        b_hi = min(hi, (blk + 1) * BALL_BLOCK)
        s0 = iptr[blk * BALL_BLOCK]                # the block's list segments (classify)
        na = nseg[blk, 0]
        ni = nseg[blk, 1]
        fq = nseg[blk, 3]
        # what the block's pairs may have moved since the rebuild: from the blocks' own
        # displacements (bdisp) while they are all this range's, which only it writes
        thr = thr_all
        if nseg[blk, 5] * BALL_BLOCK < xhi:
            thr = far_threshold(blk, nseg, bdisp)
        if fq < nseg[blk, 4] and fgap[np.uint64(s0 + fq)] <= thr:
            # far pairs that could touch by now: into the pairs apart, ascending
            f1 = fq + 1
            while f1 < nseg[blk, 4] and fgap[np.uint64(s0 + f1)] <= thr:
                f1 += 1
            for a in range(s0 + fq + 1, s0 + f1):       # (a few: insertion sort)
                v = flist[a]
                b = a - 1
                while b >= s0 + fq and flist[b] > v:
                    flist[b + 1] = flist[b]
                    b -= 1
                flist[b + 1] = v
            merge_back(ilist, s0, ni, flist, s0 + fq, s0 + f1)
            ni += f1 - fq
            nseg[blk, 3] = f1
        # pairs apart at the last cycle: new contacts? (those still apart compacted in place)
        nnew = 0
        nrem = 0
        first = 0.0                                # new contacts' first-step quarters
        for q in range(ni):
            p = ilist[np.uint64(s0 + q)]
            j = pair_j[p]
            if j >= xhi:
                while xlist[xq] < p:
                    xq += 1
                act = xbuf[xq, 12] != 0.0
                if act:
                    first -= 0.25 * xbuf[xq, 13]
            else:
                i = pair_i[p]
                dx = bs[j, 0] - bs[i, 0]
                dy = bs[j, 1] - bs[i, 1]
                dz = bs[j, 2] - bs[i, 2]
                rsum = bs[i, BS_R] + bs[j, BS_R]
                act = pair_bonded[p] != 0 or dx * dx + dy * dy + dz * dz < rsum * rsum
                if act:                            # (the law's -F_d . u dt at this state,
                    first -= 0.25 * (dt * pair_state_power(    # the bits of cross_group's)
                        dx, dy, dz, bs[i, BS_R], bs[j, BS_R], bs[i, BS_M], bs[j, BS_M],
                        bs[i, 3], bs[i, 4], bs[i, 5], bs[i, 6], bs[i, 7], bs[i, 8], bs[j, 3],
                        bs[j, 4], bs[j, 5], bs[j, 6], bs[j, 7], bs[j, 8], pair_shear[p, 0],
                        pair_shear[p, 1], pair_shear[p, 2], pair_bonded[p], lp, fric,
                        dp_mode, tenf, shearf, shear_limited, dt))
            ilist[np.uint64(s0 + nrem)] = p
            nwbuf[np.uint64(s0 + nnew)] = p
            if act:
                nnew += 1
            else:
                nrem += 1
        if nnew > 0:
            # merge the new contacts into the block's list, ascending
            qa = s0
            qe = s0 + na
            qn = s0
            qne = s0 + nnew
            m = s0
            while qa < qe or qn < qne:
                if qn >= qne or (qa < qe and alist[qa] < nwbuf[qn]):
                    lbuf[m] = alist[qa]
                    qa += 1
                else:
                    lbuf[m] = nwbuf[qn]
                    qn += 1
                m += 1
            L = lbuf[s0:m]
            changes += nnew
        else:
            L = alist[s0:s0 + na]
        pe[blk, 3] = first
        nL = L.shape[0]
        nsurv = 0                                  # pairs still in contact (alist, in place)
        ngone = 0                                  # pairs that separated (gbuf)
        q0 = 0
        while True:
            q1 = min(nL, q0 + KB)
            nb_ = q1 - q0
            if nb_ > 0:
                for k in range(nb_):
                    p = L[np.uint64(q0 + k)]
                    i = pair_i[p]
                    j = pair_j[p]
                    if j >= xhi:
                        typ[k] = 2                     # a cross pair: computed before
                        continue
                    dx = bs[j, 0] - bs[i, 0]
                    dy = bs[j, 1] - bs[i, 1]
                    dz = bs[j, 2] - bs[i, 2]
                    ri = bs[i, BS_R]
                    rj = bs[j, BS_R]
                    rsum = ri + rj
                    d2 = dx * dx + dy * dy + dz * dz
                    bonded = pair_bonded[p]
                    if bonded == 0 and d2 >= rsum * rsum:
                        typ[k] = 0                     # contact gone: its closing quarter
                        ge[k] = 0.25 * dt * pair_power_call(
                            dx, dy, dz, ri, rj, bs[i, BS_M], bs[j, BS_M], bs[i, 3], bs[i, 4],
                            bs[i, 5], bs[i, 6], bs[i, 7], bs[i, 8], bs[j, 3], bs[j, 4],
                            bs[j, 5], bs[j, 6], bs[j, 7], bs[j, 8], lp, fric, dp_mode, tenf,
                            shearf, shear_limited, dt)
                        continue
                    d = math.sqrt(d2)
                    overlap = rsum - d
                    if overlap > mof * min(ri, rj) or d == 0.0:
                        return changes, 0.0, ERR_OVERLAP, i, j
                    nx = dx / d
                    ny = dy / d
                    nz = dz / d
                    ai = ri - 0.5 * overlap            # centre -> contact point distances
                    aj = rj - 0.5 * overlap
                    vix = bs[i, 3] + ai * (bs[i, 7] * nz - bs[i, 8] * ny)
                    viy = bs[i, 4] + ai * (bs[i, 8] * nx - bs[i, 6] * nz)
                    viz = bs[i, 5] + ai * (bs[i, 6] * ny - bs[i, 7] * nx)
                    vjx = bs[j, 3] - aj * (bs[j, 7] * nz - bs[j, 8] * ny)
                    vjy = bs[j, 4] - aj * (bs[j, 8] * nx - bs[j, 6] * nz)
                    vjz = bs[j, 5] - aj * (bs[j, 6] * ny - bs[j, 7] * nx)
                    buf[F_NX * KS + k] = nx
                    buf[F_NY * KS + k] = ny
                    buf[F_NZ * KS + k] = nz
                    buf[F_OV * KS + k] = overlap
                    buf[F_VX * KS + k] = vjx - vix
                    buf[F_VY * KS + k] = vjy - viy
                    buf[F_VZ * KS + k] = vjz - viz
                    buf[F_SX * KS + k] = pair_shear[p, 0]
                    buf[F_SY * KS + k] = pair_shear[p, 1]
                    buf[F_SZ * KS + k] = pair_shear[p, 2]
                    buf[R_RI * KS + k] = ri
                    buf[R_RJ * KS + k] = rj
                    buf[R_MI * KS + k] = bs[i, BS_M]
                    buf[R_MJ * KS + k] = bs[j, BS_M]
                    buf[F_AI * KS + k] = ai
                    buf[F_AJ * KS + k] = aj
                    buf[F_IM * KS + k] = bs[i, BS_MIM] + bs[j, BS_MIM]
                    if shear_p:
                        buf[F_IR * KS + k] = ai * ai * bs[i, BS_MII] + aj * aj * bs[j, BS_MII]
                    typ[k] = 3 if bonded != 0 else 1
                pair_law_batch(nb_, buf, fric, dp_mode, dt, lp)
                for k in range(nb_):
                    t = typ[k]
                    if t == 3 or (t == 1 and buf[O_FLAG * KS + k] != 0.0):
                        p = L[np.uint64(q0 + k)]
                        pair_bonded[p] = law_fallback(k, buf, pair_bonded[p], tenf, shearf,
                                                      shear_limited, dp_mode, dt)
                du_batch(nb_, buf, lp[5] != 0.0, dt)
                for k in range(nb_):
                    p = L[np.uint64(q0 + k)]
                    i = pair_i[p]
                    blk = i // BALL_BLOCK
                    if blk != cur:
                        if cur >= 0:
                            pe[cur, 0] = ld
                            pe[cur, 1] = ls
                            pe[cur, 2] = lb
                        cur = blk
                        ld = 0.0
                        ls = 0.0
                        lb = 0.0
                    t = typ[k]
                    if t == 0:
                        ld += ge[k]
                        pair_shear[p, 0] = 0.0         # contact gone: history forgotten
                        pair_shear[p, 1] = 0.0
                        pair_shear[p, 2] = 0.0
                        pair_fn[p] = 0.0
                        gbuf[np.uint64(s0 + ngone)] = p
                        ngone += 1
                        changes += 1
                        continue
                    if t == 2:
                        # a cross pair: computed before, its part for j already scattered
                        while xlist[xp] < p:
                            xp += 1
                        if xbuf[xp, 12] == 0.0:
                            ld += xbuf[xp, 9]          # (gone: its closing quarter)
                            gbuf[np.uint64(s0 + ngone)] = p
                            ngone += 1
                            changes += 1
                            continue
                        alist[np.uint64(s0 + nsurv)] = p
                        nsurv += 1
                        ai = xbuf[xp, 6]
                        acc[i, 0] -= xbuf[xp, 0]
                        acc[i, 1] -= xbuf[xp, 1]
                        acc[i, 2] -= xbuf[xp, 2]
                        acc[i, 3] -= ai * xbuf[xp, 3]
                        acc[i, 4] -= ai * xbuf[xp, 4]
                        acc[i, 5] -= ai * xbuf[xp, 5]
                        acc[i, 6] += xbuf[xp, 8]
                        ld += xbuf[xp, 9]
                        ls += xbuf[xp, 10]
                        lb += xbuf[xp, 11]
                        continue
                    j = pair_j[p]
                    alist[np.uint64(s0 + nsurv)] = p
                    nsurv += 1
                    pair_shear[p, 0] = buf[O_SX * KS + k]
                    pair_shear[p, 1] = buf[O_SY * KS + k]
                    pair_shear[p, 2] = buf[O_SZ * KS + k]
                    if final:
                        pair_fn[p] = buf[O_FN * KS + k]
                    fx = buf[O_FX * KS + k]
                    fy = buf[O_FY * KS + k]
                    fz = buf[O_FZ * KS + k]
                    cx = buf[O_CX * KS + k]
                    cy = buf[O_CY * KS + k]
                    cz = buf[O_CZ * KS + k]
                    ai = buf[F_AI * KS + k]
                    aj = buf[F_AJ * KS + k]
                    acc[j, 0] += fx
                    acc[j, 1] += fy
                    acc[j, 2] += fz
                    acc[i, 0] -= fx
                    acc[i, 1] -= fy
                    acc[i, 2] -= fz
                    acc[i, 3] -= ai * cx
                    acc[i, 4] -= ai * cy
                    acc[i, 5] -= ai * cz
                    acc[j, 3] -= aj * cx
                    acc[j, 4] -= aj * cy
                    acc[j, 5] -= aj * cz
                    if final:
                        fm = math.sqrt(fx * fx + fy * fy + fz * fz)
                        acc[i, 6] += fm
                        acc[j, 6] += fm
                    ld += buf[O_DASH * KS + k] - buf[O_DU * KS + k]
                    ls += buf[O_SLIP * KS + k]
                    lb += buf[O_BOND * KS + k]
            lim = pair_i[L[q1]] if q1 < nL else b_hi
            if lim > nxt:
                # ---- walls of the balls nxt <= b < lim (their candidates are contiguous)
                c_hi = bw_ptr[lim]
                for c0 in range(bw_ptr[nxt], c_hi, KB):
                    nw_ = min(c_hi, c0 + KB) - c0
                    for k in range(nw_):
                        c = c0 + k
                        if c + PF_WALL < wc_ball.shape[0]:
                            prefetch(wsh2, wc_ball[c + PF_WALL], 3 * bw_w[c + PF_WALL])
                        b = wc_ball[c]
                        w = bw_w[c]
                        r = radius[b]
                        overlap, nx, ny, nz = wall_contact(
                            wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2], wdir[w, 0],
                            wdir[w, 1], wdir[w, 2], wradius[w], wextent[w, 0], wextent[w, 1],
                            bs[b, 0], bs[b, 1], bs[b, 2], r)
                        if overlap <= 0.0:
                            typ[k] = 0
                            ge[k] = 0.0
                            if wout[c, 3] != 0.0:      # it touched at the last step
                                ge[k] = 0.25 * dt * wall_power_call(
                                    overlap, nx, ny, nz, r, bs[b, 3], bs[b, 4], bs[b, 5],
                                    bs[b, 6], bs[b, 7], bs[b, 8], wvel[w, 0], wvel[w, 1],
                                    wvel[w, 2], wk[c, 0], wk[c, 1], wk[c, 2], wk[c, 3], wfric[w],
                                    dp_mode, dt)
                            continue
                        if overlap > mof * r:
                            return changes, 0.0, ERR_OVERLAP, b, -1 - w   # walls: -1 - index
                        typ[k] = 1
                        a = r - 0.5 * overlap
                        buf[F_IM * KS + k] = bs[b, BS_MIM] + (1.0 / wmass[w] if wmass[w] > 0.0
                                                              else 0.0)
                        buf[F_IR * KS + k] = a * a * bs[b, BS_MII]
                        buf[F_NX * KS + k] = nx
                        buf[F_NY * KS + k] = ny
                        buf[F_NZ * KS + k] = nz
                        buf[F_OV * KS + k] = overlap
                        buf[F_VX * KS + k] = bs[b, 3] - a * (bs[b, 7] * nz - bs[b, 8] * ny) - wvel[w, 0]
                        buf[F_VY * KS + k] = bs[b, 4] - a * (bs[b, 8] * nx - bs[b, 6] * nz) - wvel[w, 1]
                        buf[F_VZ * KS + k] = bs[b, 5] - a * (bs[b, 6] * ny - bs[b, 7] * nx) - wvel[w, 2]
                        buf[F_SX * KS + k] = wshear[b, w, 0]
                        buf[F_SY * KS + k] = wshear[b, w, 1]
                        buf[F_SZ * KS + k] = wshear[b, w, 2]
                        buf[F_KN * KS + k] = wk[c, 0]
                        buf[F_KS * KS + k] = wk[c, 1]
                        buf[F_CN * KS + k] = wk[c, 2]
                        buf[F_CS * KS + k] = wk[c, 3]
                        buf[F_FR * KS + k] = wfric[w]
                        buf[F_AI * KS + k] = a
                    law_batch(nw_, buf, dp_mode, dt)
                    for k in range(nw_):
                        if typ[k] == 1 and buf[O_FLAG * KS + k] != 0.0:
                            law_fallback(k, buf, 0, 0.0, 0.0, False, dp_mode, dt)
                    du_batch(nw_, buf, True, dt)
                    for k in range(nw_):
                        c = c0 + k
                        b = wc_ball[c]
                        w = bw_w[c]
                        blk = b // BALL_BLOCK
                        if blk != cwb:
                            if cwb >= 0:
                                be[cwb, 0] = wd
                                be[cwb, 1] = wsl
                                be[cwb, 2] = wb
                                be[cwb, 3] = ww
                            cwb = blk
                            wd = 0.0
                            wsl = 0.0
                            wb = 0.0
                            ww = 0.0
                        if typ[k] == 0:
                            wd += ge[k]
                            wshear[b, w, 0] = 0.0
                            wshear[b, w, 1] = 0.0
                            wshear[b, w, 2] = 0.0
                            wout[c, 0] = 0.0
                            wout[c, 1] = 0.0
                            wout[c, 2] = 0.0
                            wout[c, 3] = 0.0
                            continue
                        wshear[b, w, 0] = buf[O_SX * KS + k]
                        wshear[b, w, 1] = buf[O_SY * KS + k]
                        wshear[b, w, 2] = buf[O_SZ * KS + k]
                        was = wout[c, 3]               # 0: its first step (forces.py)
                        gx = buf[O_FX * KS + k]
                        gy = buf[O_FY * KS + k]
                        gz = buf[O_FZ * KS + k]
                        a = buf[F_AI * KS + k]
                        acc[b, 0] += gx
                        acc[b, 1] += gy
                        acc[b, 2] += gz
                        wout[c, 0] = gx
                        wout[c, 1] = gy
                        wout[c, 2] = gz
                        wout[c, 3] = buf[O_FN * KS + k]
                        acc[b, 3] -= a * buf[O_CX * KS + k]
                        acc[b, 4] -= a * buf[O_CY * KS + k]
                        acc[b, 5] -= a * buf[O_CZ * KS + k]
                        if final:
                            acc[b, 6] += math.sqrt(gx * gx + gy * gy + gz * gz)
                        e_dash = buf[O_DASH * KS + k]
                        wd += e_dash - buf[O_DU * KS + k]
                        if was == 0.0:
                            wd -= 0.25 * e_dash
                        wsl += buf[O_SLIP * KS + k]
                        wb += buf[O_BOND * KS + k]
                        if wmass[w] <= 0.0:            # a driven wall does work on the balls
                            ww += (gx * wvel[w, 0] + gy * wvel[w, 1] + gz * wvel[w, 2]) * dt
                # ---- law of motion of the balls nxt <= b < lim (as integrate.integrate_balls)
                for bb in range(nxt, lim):
                    b = np.uint64(bb)                  # (unsigned: no wraparound code)
                    blk = bb // BALL_BLOCK
                    # the leading edge of the sweep's window of second balls j
                    lead = bb + nseg[blk, 2]
                    prefetch(bs, lead, 0)
                    prefetch(bs, lead, 8)
                    prefetch(acc, lead, 0)
                    if blk != cmb:
                        if cmb >= 0:
                            be[cmb, 4] = e_local
                            be[cmb, 5] = e_grav
                            be[cmb, 6] = e_fixed
                            bdisp[cmb] = math.sqrt(bd2)
                        cmb = blk
                        e_local = 0.0
                        e_grav = 0.0
                        e_fixed = 0.0
                        bd2 = 0.0
                    fx = acc[b, 0]
                    fy = acc[b, 1]
                    fz = acc[b, 2]
                    tx = acc[b, 3]
                    ty = acc[b, 4]
                    tz = acc[b, 5]
                    mode = bs[b, BS_MODE]
                    if final or mode == 2.0:
                        force[b, 0] = fx
                        force[b, 1] = fy
                        force[b, 2] = fz
                        torque[b, 0] = tx
                        torque[b, 1] = ty
                        torque[b, 2] = tz
                        fmag[b] = acc[b, 6]
                    for c in range(7):
                        acc[b, c] = 0.0
                    if mode == 2.0:
                        continue                       # a pebble: its clump moves it
                    if mode == 1.0:
                        e_fixed -= (fx * bs[b, 3] + fy * bs[b, 4] + fz * bs[b, 5]) * dt
                        e_fixed -= (tx * bs[b, 6] + ty * bs[b, 7] + tz * bs[b, 8]) * dt
                        for k in range(3):
                            bs[b, BS_X + k] += bs[b, BS_V + k] * dt
                    else:
                        m = bs[b, BS_M]
                        inv_m = bs[b, BS_IM]
                        inv_i = bs[b, BS_II]
                        for k in range(3):
                            f = (fx if k == 0 else (fy if k == 1 else fz)) + m * gravity[k]
                            v = bs[b, BS_V + k]
                            if local_damping > 0.0 and v != 0.0:
                                fd = -local_damping * abs(f) * (1.0 if v > 0.0 else -1.0)
                                e_local -= fd * v * dt
                                f += fd
                            v += f * inv_m * dt
                            e_grav += m * gravity[k] * v * dt
                            bs[b, BS_V + k] = v
                            bs[b, BS_X + k] += v * dt
                            t = tx if k == 0 else (ty if k == 1 else tz)
                            om = bs[b, BS_W + k]
                            if local_damping > 0.0 and om != 0.0:
                                td = -local_damping * abs(t) * (1.0 if om > 0.0 else -1.0)
                                e_local -= td * om * dt
                                t += td
                            bs[b, BS_W + k] = om + t * inv_i * dt
                        if ecode == 0 and not (math.isfinite(bs[b, 3]) and math.isfinite(bs[b, 4])
                                               and math.isfinite(bs[b, 5])):
                            ecode = ERR_NONFINITE
                            eball = bb
                    ex = bs[b, 0] - pos_ref[b, 0]
                    ey = bs[b, 1] - pos_ref[b, 1]
                    ez = bs[b, 2] - pos_ref[b, 2]
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 > d2max:
                        d2max = d2
                    if d2 > bd2:
                        bd2 = d2
                nxt = lim
            if q1 >= nL:
                break
            q0 = q1
        if ngone > 0:
            # the separated pairs into the block's ilist segment
            merge_back(ilist, s0, nrem, gbuf, s0, s0 + ngone)
        nseg[blk, 0] = nsurv
        nseg[blk, 1] = nrem + ngone
    if cur >= 0:
        pe[cur, 0] = ld
        pe[cur, 1] = ls
        pe[cur, 2] = lb
    if cwb >= 0:
        be[cwb, 0] = wd
        be[cwb, 1] = wsl
        be[cwb, 2] = wb
        be[cwb, 3] = ww
    if cmb >= 0:
        be[cmb, 4] = e_local
        be[cmb, 5] = e_grav
        be[cmb, 6] = e_fixed
        bdisp[cmb] = math.sqrt(bd2)
    return changes, d2max, ecode, eball, eball


# ---------------------------------------------------------------- after the balls
@njit(cache=True)
def _finish_step(energy, pe, be, wforce, wc_ptr, wc_idx, wout, wkind, bpos, bvel, bquat,
                 bangmom, bmass, binertia, pos, vel, angvel, force, torque, body, offset,
                 pos_ref, wpoint, wvel, wmass, wactive, wpoint_ref, gravity, local_damping, dt,
                 half_skin2, d2max, bs, bdisp, final):
    """Energies over blocks in block order, the walls' forces and motion,
    the clumps. Returns (NEED_* for the cycle, the largest squared displacement of a ball
    since the last rebuild: d2max, the balls', with the clumps' pebbles).

    The force on a wall is summed every cycle only for a wall with mass (its motion needs
    it); the others' are summed in the last cycle of a call (``final``), as nothing reads
    them before: a serial loop over all wall candidates (a few thousand in W1) saved per
    cycle."""
    pd = 0.0
    ps = 0.0
    pb = 0.0
    for blk in range(pe.shape[0]):
        pd += pe[blk, 0] + pe[blk, 3]
        ps += pe[blk, 1]
        pb += pe[blk, 2]
    t = np.zeros(7)
    for blk in range(be.shape[0]):
        for k in range(7):
            t[k] += be[blk, k]
    energy[2] += pd
    energy[3] += ps
    energy[4] += pb
    energy[2] += t[0]
    energy[3] += t[1]
    energy[4] += t[2]
    energy[6] += t[3]
    energy[5] += t[4]
    energy[7] += t[5]
    energy[8] += t[6]
    for w in range(wkind.shape[0]):
        if not (final or (wmass[w] > 0.0 and wactive[w])):
            continue
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for k in range(wc_ptr[w], wc_ptr[w + 1]):
            c = wc_idx[k]
            sx -= wout[c, 0]
            sy -= wout[c, 1]
            sz -= wout[c, 2]
        wforce[w, 0] = sx
        wforce[w, 1] = sy
        wforce[w, 2] = sz
    if bmass.shape[0] > 0:
        integrate_bodies(bpos, bvel, bquat, bangmom, bmass, binertia, pos, vel, angvel, force,
                         torque, body, offset, gravity, local_damping, dt, energy)
        for i in range(pos.shape[0]):
            if body[i] >= 0:
                for k in range(3):
                    bs[i, BS_X + k] = pos[i, k]
                    bs[i, BS_V + k] = vel[i, k]
                    bs[i, BS_W + k] = angvel[i, k]
                d2 = displacement2(pos, pos_ref, i)
                d2max = max(d2max, d2)
                blk = i // BALL_BLOCK              # (the sweep left the pebbles out)
                bdisp[blk] = max(bdisp[blk], math.sqrt(d2))
    integrate_walls(wpoint, wvel, wmass, wactive, wforce, gravity, dt, energy)
    if d2max > half_skin2:
        return NEED_REBUILD, d2max
    for w in range(wkind.shape[0]):
        if wactive[w]:
            ex = wpoint[w, 0] - wpoint_ref[w, 0]
            ey = wpoint[w, 1] - wpoint_ref[w, 1]
            ez = wpoint[w, 2] - wpoint_ref[w, 2]
            if ex * ex + ey * ey + ez * ez > half_skin2:
                return NEED_WALLS, d2max
    return NEED_NONE, d2max


@njit(cache=True)
def strain_energy(pair_i, pair_j, pair_fn, pair_shear, radius, lp, wout, wc_ball, bw_w, wk,
                  wshear):
    """Energy stored in the linear springs of all contacts (pairs, then walls)."""
    total = 0.0
    npair = pair_fn.shape[0]
    for b0 in range(0, npair, 1024):
        loc = 0.0
        for p in range(b0, min(npair, b0 + 1024)):
            fn = pair_fn[p]
            s2 = pair_shear[p, 0] ** 2 + pair_shear[p, 1] ** 2 + pair_shear[p, 2] ** 2
            if fn == 0.0 and s2 == 0.0:
                continue
            kn, ks = ball_ball_stiffness(radius[pair_i[p]], radius[pair_j[p]], lp[0], lp[1],
                                         lp[2], lp[3])
            loc += 0.5 * fn * fn / kn + 0.5 * s2 / ks
        total += loc
    loc = 0.0
    for c in range(wc_ball.shape[0]):
        fn = wout[c, 3]
        b = wc_ball[c]
        w = bw_w[c]
        loc += 0.5 * fn * fn / wk[c, 0] + 0.5 * (wshear[b, w, 0] ** 2 + wshear[b, w, 1] ** 2
                                                + wshear[b, w, 2] ** 2) / wk[c, 1]
    return total + loc


@njit(cache=True)
def contacts_dashpot_power(pair_i, pair_j, pair_shear, pair_bonded, iptr, alist, nseg, bs, lp,
                           fric, dp_mode, tenf, shearf, shear_limited, wout, wc_ball, bw_w, wk,
                           wkind, wpoint, wdir, wradius, wextent, wvel, wfric, walls, dt):
    """The dashpot power of the pairs in contact (alist) and, with ``walls``, of the wall
    contacts of the last step (wout[:, 3] != 0), at the packed state: a call's opening and
    closing quarters of the dashpot work (forces.py)."""
    total = 0.0
    nb = bs.shape[0]
    for blk in range(nseg.shape[0]):
        s0 = iptr[blk * BALL_BLOCK]
        for q in range(nseg[blk, 0]):
            p = alist[s0 + q]
            i = pair_i[p]
            j = pair_j[p]
            total += pair_dashpot_power(
                bs[j, 0] - bs[i, 0], bs[j, 1] - bs[i, 1], bs[j, 2] - bs[i, 2], bs[i, BS_R],
                bs[j, BS_R], bs[i, BS_M], bs[j, BS_M], bs[i, 3], bs[i, 4], bs[i, 5], bs[i, 6],
                bs[i, 7], bs[i, 8], bs[j, 3], bs[j, 4], bs[j, 5], bs[j, 6], bs[j, 7], bs[j, 8],
                pair_shear[p, 0], pair_shear[p, 1], pair_shear[p, 2], pair_bonded[p], lp, fric,
                dp_mode, tenf, shearf, shear_limited, dt)
    if walls:
        for c in range(wc_ball.shape[0]):
            if wout[c, 3] == 0.0:
                continue
            b = wc_ball[c]
            w = bw_w[c]
            r = bs[b, BS_R]
            overlap, nx, ny, nz = wall_contact(
                wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2], wdir[w, 0], wdir[w, 1],
                wdir[w, 2], wradius[w], wextent[w, 0], wextent[w, 1], bs[b, 0], bs[b, 1],
                bs[b, 2], r)
            total += wall_dashpot_power(overlap, nx, ny, nz, r, bs[b, 3], bs[b, 4], bs[b, 5],
                                        bs[b, 6], bs[b, 7], bs[b, 8], wvel[w, 0], wvel[w, 1],
                                        wvel[w, 2], wk[c, 0], wk[c, 1], wk[c, 2], wk[c, 3],
                                        wfric[w], dp_mode, dt)
    return total


# ---------------------------------------------------------------- the cycles
@njit(cache=True, nogil=True)
def advance_serial(n, pos, vel, angvel, force, torque, fmag, radius, mass, fixed, body, offset,
                   bpos, bvel, bquat, bangmom, bmass, binertia, wkind, wpoint, wdir, wradius,
                   wextent, wvel, wmass, wactive, wfric, wforce, wshear, pair_i, pair_j,
                   pair_shear, pair_fn, pair_bonded, pos_ref, wpoint_ref, half_skin2, lp, iptr,
                   inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr,
                   wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf, fric, dp_mode, tenf, shearf,
                   shear_limited, gravity, local_damping, dt, mof, energy, err):
    """Run up to n cycles on the calling thread; returns (cycles done, NEED_*)."""
    nb = pos.shape[0]
    npair = pair_i.shape[0]
    nbb = (nb + BALL_BLOCK - 1) // BALL_BLOCK
    acc[:] = 0.0                     # per ball: fx fy fz tx ty tz |F| (one cache line)
    pe = np.zeros((nbb, 4))
    be = np.zeros((nbb, 7))
    pack_balls(pos, vel, angvel, radius, mass, inv, fixed, body, bs)
    xlist = np.zeros(0, np.int64)
    xbuf = np.zeros((0, NX))
    wout = np.zeros((bw_w.shape[0], 4))
    d2now = block_displacements(bs, pos_ref, bdisp)   # (balls may have been moved since)
    if nl[2]:
        classify(pair_i, pair_j, pair_shear, pair_fn, pair_bonded, bs, pos_ref, iptr, alist,
                 ilist, flist, fgap, bdisp, nseg)
        nl[2] = 0
    # the call opens its contacts (the walls': at their first step, as wout is 0)
    energy[2] -= 0.25 * dt * contacts_dashpot_power(
        pair_i, pair_j, pair_shear, pair_bonded, iptr, alist, nseg, bs, lp, fric, dp_mode, tenf,
        shearf, shear_limited, wout, wc_ball, bw_w, wk, wkind, wpoint, wdir, wradius, wextent,
        wvel, wfric, False, dt)
    done = 0
    need = NEED_NONE
    for s in range(n):
        final = s == n - 1
        changes, d2max, ecode, e1, e2 = range_step(
            0, nb, nb, final, d2now, pair_i, pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr,
            nseg, alist, ilist, flist, fgap, bdisp, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be,
            bs, pos, vel, angvel, force, torque, fmag, radius, mass, inv, fixed, body, pos_ref,
            bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel, wmass,
            wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited, gravity, local_damping, dt,
            mof)
        if ecode != 0:
            err[0] = ecode
            err[1] = e1
            err[2] = e2
            if ecode == ERR_OVERLAP:
                unpack_balls(bs, pos, vel, angvel)
                return s, NEED_NONE
        wsum = final or ecode != 0                 # the walls' forces (see _finish_step)
        need, d2now = _finish_step(energy, pe, be, wforce, wc_ptr, wc_idx, wout, wkind, bpos,
                                   bvel, bquat, bangmom, bmass, binertia, pos, vel, angvel,
                                   force, torque, body, offset, pos_ref, wpoint, wvel, wmass,
                                   wactive, wpoint_ref, gravity, local_damping, dt,
                                   half_skin2, d2max, bs, bdisp, wsum)
        if ecode != 0:
            unpack_balls(bs, pos, vel, angvel)
            return s, NEED_NONE
        done = s + 1
        if need != NEED_NONE:
            break
    if done > 0:
        energy[2] += 0.25 * dt * contacts_dashpot_power(      # ... and closes them
            pair_i, pair_j, pair_shear, pair_bonded, iptr, alist, nseg, bs, lp, fric, dp_mode,
            tenf, shearf, shear_limited, wout, wc_ball, bw_w, wk, wkind, wpoint, wdir, wradius,
            wextent, wvel, wfric, True, dt)
        energy[1] = strain_energy(pair_i, pair_j, pair_fn, pair_shear, radius, lp, wout,
                                  wc_ball, bw_w, wk, wshear)
    unpack_balls(bs, pos, vel, angvel)
    return done, need


# ---------------------------------------------------------------- the threads
# A parallel window: one numba parallel region runs the cycles of a window (up to
# Simulation.rebalance_every of them), not one region per cycle (starting and joining a
# region cost ~2 % of a two-thread W1 cycle), and the cross pairs' law runs on the threads,
# not serially before the ranges. The threads hand work to each other through ``ctl``
# (int64 slots, one cache line each):
C_OPEN = 0              # the open cycle (its stamp: 1 + its index in the window)
C_STOP = 8              # 1: the window is over (its last cycle done, a rebuild, an error)
C_NDONE = 16            # ranges done in the window (cycle k is complete at (k + 1) * nt)
C_TSTART = 24           # time-stamp counter at the open of the cycle
C_DONE = 32             # cycles done in the call, after the window (results for the caller)
C_NEED = 40             # ... NEED_* of the last cycle
C_ECODE = 48            # ... an error code
C_NSLOW = 56            # ... parallel cycles slower than two serial ones
C_ABORT = 64            # 1: a cross pair overlaps too much (the ranges are skipped)
C_RANGES = 72           # claims of the ranges, of the cross groups, groups done (8 apart)
# Every task of a cycle (a range: its balls and the pairs of their first index; a cross
# group: the pairs whose second ball j is in a range, see cross_groups) is claimed by the
# first thread to come to it (compare-and-swap of the cycle's stamp into its slot): each
# thread takes its own range first and then any range not yet taken, so a thread that is
# late (its vCPU given to another process) has its range done by the other, and a thread
# waits only for a task another thread is running. So no schedule of the numba threads,
# not even all iterations on one thread, can dead-lock. The last thread to finish a range
# of a cycle does the serial end of the cycle (finish_cycle) and opens the next one.
# Which thread does what changes no bit (the module docstring).


@njit(cache=True, inline="always")
def ctl_stats(nt):
    """First of the four ``ctl`` slots where finish_cycle sums the window's parallel cycles
    (count, their times, their slowest ranges' times, their ranges' summed times; ticks)."""
    return C_RANGES + 24 * nt + 8


@njit(cache=True, inline="always")
def ctl_size(nt):
    """Length of the ``ctl`` array of nt ranges."""
    return ctl_stats(nt) + 4


@njit(cache=True, inline="always")
def claim(ctl, slot, stamp):
    """Whether this thread takes the task in ``slot`` for the cycle ``stamp``."""
    v = atomic_load(ctl, slot)
    return v < stamp and atomic_cas(ctl, slot, v, stamp)


@njit(cache=True)
def ensure_group(g, stamp, nt, ctl, xlist, xg, xgptr, xerr, xbuf, pair_i, pair_j,
                 pair_shear, pair_fn, pair_bonded, lp, bs, fric, dp_mode, tenf, shearf,
                 shear_limited, dt, mof, acc, final):
    """Cross group g of this cycle done when this returns: computed here if no thread has
    claimed it yet, else waited for (its law never waits for anything)."""
    g0 = xgptr[g]
    g1 = xgptr[g + 1]
    if g1 <= g0:
        return
    if claim(ctl, C_RANGES + 8 * (nt + g), stamp):
        bad = cross_group(xlist, xg, g0, g1, xbuf, pair_i, pair_j, pair_shear, pair_fn,
                          pair_bonded, lp, bs, fric, dp_mode, tenf, shearf, shear_limited,
                          dt, mof, acc, final)
        xerr[g] = bad
        if bad >= 0:
            atomic_store(ctl, C_ABORT, 1)
        atomic_store(ctl, C_RANGES + 8 * (2 * nt + g), stamp)
    else:
        while atomic_load(ctl, C_RANGES + 8 * (2 * nt + g)) < stamp:
            cpu_relax()


@njit(cache=True)
def run_range(t, stamp, slot, final, nt, ctl, bounds, xg, xgptr, xerr, tres, td2, tcyc, pair_i,
              pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr, nseg, alist, ilist, flist, fgap,
              bdisp, dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs, pos, vel, angvel,
              force, torque, fmag, radius, mass, inv, fixed, body, pos_ref, bw_ptr, bw_w, wk,
              wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wfric, wshear,
              fric, dp_mode, tenf, shearf, shear_limited, gravity, local_damping, dt, mof):
    """Range t of a cycle: its cross group first (the law of the pairs into its balls j,
    which precedes their own terms), then ``range_step`` over its balls up to the first
    block with a cross pair of its own (xbuf), the later ranges' groups, and the rest."""
    c0 = cycle_counter()
    lo = bounds[t]
    hi = bounds[t + 1]
    if t > 0:
        ensure_group(t, stamp, nt, ctl, xlist, xg, xgptr, xerr, xbuf, pair_i, pair_j,
                     pair_shear, pair_fn, pair_bonded, lp, bs, fric, dp_mode, tenf, shearf,
                     shear_limited, dt, mof, acc, final)
    d2max = 0.0
    ecode = 0
    e1 = 0
    e2 = 0
    if atomic_load(ctl, C_ABORT) == 0:
        xb = hi
        x0 = np.searchsorted(xlist, iptr[lo])
        if x0 < xlist.shape[0] and pair_i[xlist[x0]] < hi:
            xb = max(lo, (pair_i[xlist[x0]] // BALL_BLOCK) * BALL_BLOCK)
        _, d2max, ecode, e1, e2 = range_step(
            lo, xb, hi, final, dnow[0], pair_i, pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr,
            nseg, alist, ilist, flist, fgap, bdisp, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be,
            bs, pos, vel, angvel, force, torque, fmag, radius, mass, inv, fixed, body, pos_ref,
            bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel, wmass,
            wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited, gravity, local_damping, dt,
            mof)
        if ecode != ERR_OVERLAP and xb < hi:
            for g in range(t + 1, nt):
                ensure_group(g, stamp, nt, ctl, xlist, xg, xgptr, xerr, xbuf, pair_i,
                             pair_j, pair_shear, pair_fn, pair_bonded, lp, bs, fric,
                             dp_mode, tenf, shearf, shear_limited, dt, mof, acc, final)
            if atomic_load(ctl, C_ABORT) == 0:
                _, d2, ec2, f1, f2 = range_step(
                    xb, hi, hi, final, dnow[0], pair_i, pair_j, pair_shear, pair_fn, pair_bonded,
                    lp, iptr, nseg, alist, ilist, flist, fgap, bdisp, lbuf, nwbuf, gbuf, xlist,
                    xbuf, acc, pe, be, bs, pos, vel, angvel, force, torque, fmag, radius, mass,
                    inv, fixed, body, pos_ref, bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint,
                    wdir, wradius, wextent, wvel, wmass, wfric, wshear, fric, dp_mode, tenf,
                    shearf, shear_limited, gravity, local_damping, dt, mof)
                d2max = max(d2max, d2)
                if ecode == 0:
                    ecode = ec2
                    e1 = f1
                    e2 = f2
    tres[t, 0] = ecode
    tres[t, 1] = e1
    tres[t, 2] = e2
    td2[t] = d2max
    tcyc[slot, t] = cycle_counter() - c0


@njit(cache=True)
def finish_cycle(s, stamp, slot, final, nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg,
                 xgptr, xerr, tres, td2, tcyc, tstep, err, energy, wforce, wc_ptr, wc_idx, bpos,
                 bvel, bquat, bangmom, bmass, binertia, offset, wactive, wpoint_ref, half_skin2,
                 pair_i, pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr, nseg, alist, ilist,
                 flist, fgap, bdisp, dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs, pos,
                 vel, angvel, force, torque, fmag, radius, mass, inv, fixed, body, pos_ref, bw_ptr,
                 bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel, wmass,
                 wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited, gravity, local_damping,
                 dt, mof):
    """The serial end of cycle s (as the serial loop: errors, _finish_step), then the next
    cycle opened or the window stopped."""
    ecode = 0
    bad = -1
    for g in range(nt):
        if xerr[g] >= 0 and (bad < 0 or xerr[g] < bad):
            bad = xerr[g]
    if bad >= 0:
        ecode = ERR_OVERLAP
        err[0] = ERR_OVERLAP
        err[1] = pair_i[bad]
        err[2] = pair_j[bad]
    d2max = 0.0
    for t in range(nt):
        d2max = max(d2max, td2[t])
        if ecode == 0 and tres[t, 0] != 0:
            ecode = tres[t, 0]
            err[0] = tres[t, 0]
            err[1] = tres[t, 1]
            err[2] = tres[t, 2]
    ctl[C_DONE] = s
    if ecode == ERR_OVERLAP:
        ctl[C_ECODE] = ecode
        atomic_store(ctl, C_STOP, 1)
        return
    wsum = final or ecode != 0                     # the walls' forces (see _finish_step)
    need, dnow[0] = _finish_step(energy, pe, be, wforce, wc_ptr, wc_idx, wout, wkind, bpos,
                                 bvel, bquat, bangmom, bmass, binertia, pos, vel, angvel,
                                 force, torque, body, offset, pos_ref, wpoint, wvel, wmass,
                                 wactive, wpoint_ref, gravity, local_damping, dt, half_skin2,
                                 d2max, bs, bdisp, wsum)
    if ecode != 0:
        ctl[C_ECODE] = ecode
        atomic_store(ctl, C_STOP, 1)
        return
    tstep[slot] = cycle_counter() - ctl[C_TSTART]
    st = ctl_stats(nt)
    slowest = 0
    summed = 0
    for t in range(nt):
        slowest = max(slowest, tcyc[slot, t])
        summed += tcyc[slot, t]
    ctl[st] += 1
    ctl[st + 1] += tstep[slot]
    ctl[st + 2] += slowest
    ctl[st + 3] += summed
    done = s + 1
    ctl[C_DONE] = done
    nslow = ctl[C_NSLOW]
    if med_ser > 0.0 and tstep[slot] > 2.0 * med_ser:
        nslow += 1                                 # a parallel cycle slower than 2 serial
        ctl[C_NSLOW] = nslow
    if need != NEED_NONE or done >= s1 or (every > 0 and nslow >= SLOW_ABORT):
        ctl[C_NEED] = need
        atomic_store(ctl, C_STOP, 1)
    else:
        ctl[C_TSTART] = cycle_counter()
        atomic_store(ctl, C_OPEN, stamp + 1)


@njit(cache=True)
def window_worker(me, nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr, tres,
                  td2, tcyc, tstep, err, energy, wforce, wc_ptr, wc_idx, bpos, bvel, bquat,
                  bangmom, bmass, binertia, offset, wactive, wpoint_ref, half_skin2, pair_i,
                  pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr, nseg, alist, ilist, flist,
                  fgap, bdisp, dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs, pos, vel,
                  angvel, force, torque, fmag, radius, mass, inv, fixed, body, pos_ref, bw_ptr,
                  bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel, wmass,
                  wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited, gravity,
                  local_damping, dt, mof):
    """One thread's part of a window: each cycle, its own range, then any not yet taken."""
    for s in range(s0, s1):
        stamp = s - s0 + 1
        while atomic_load(ctl, C_OPEN) < stamp:
            if atomic_load(ctl, C_STOP) != 0:
                return
            cpu_relax()
        final = s == n - 1
        slot = (s - wstart) % tcyc.shape[0]
        for q in range(nt):
            t = me + q
            if t >= nt:
                t -= nt
            if not claim(ctl, C_RANGES + 8 * t, stamp):
                continue
            run_range(t, stamp, slot, final, nt, ctl, bounds, xg, xgptr, xerr, tres, td2, tcyc,
                      pair_i, pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr, nseg, alist,
                      ilist, flist, fgap, bdisp, dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be,
                      bs, pos, vel, angvel, force, torque, fmag, radius, mass, inv, fixed, body,
                      pos_ref, bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius,
                      wextent, wvel, wmass, wfric, wshear, fric, dp_mode, tenf, shearf,
                      shear_limited, gravity, local_damping, dt, mof)
            if atomic_add(ctl, C_NDONE, 1) == stamp * nt - 1:
                finish_cycle(s, stamp, slot, final, nt, s0, s1, n, every, wstart, med_ser, ctl,
                             bounds, xg, xgptr, xerr, tres, td2, tcyc, tstep, err, energy, wforce,
                             wc_ptr, wc_idx, bpos, bvel, bquat, bangmom, bmass, binertia, offset,
                             wactive, wpoint_ref, half_skin2, pair_i, pair_j, pair_shear, pair_fn,
                             pair_bonded, lp, iptr, nseg, alist, ilist, flist, fgap, bdisp, dnow,
                             lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs, pos, vel, angvel,
                             force, torque, fmag, radius, mass, inv, fixed, body, pos_ref, bw_ptr,
                             bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel,
                             wmass, wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited,
                             gravity, local_damping, dt, mof)


@njit(cache=True, parallel=True)
def window_parallel(nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr, tres, td2,
                    tcyc, tstep, err, energy, wforce, wc_ptr, wc_idx, bpos, bvel, bquat, bangmom,
                    bmass, binertia, offset, wactive, wpoint_ref, half_skin2, pair_i, pair_j,
                    pair_shear, pair_fn, pair_bonded, lp, iptr, nseg, alist, ilist, flist, fgap,
                    bdisp, dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs, pos, vel, angvel,
                    force, torque, fmag, radius, mass, inv, fixed, body, pos_ref, bw_ptr, bw_w, wk,
                    wc_ball, wout, wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wfric,
                    wshear, fric, dp_mode, tenf, shearf, shear_limited, gravity, local_damping, dt,
                    mof):
    """The parallel region of a window: ``window_worker`` on each of the nt numba threads.
    (A function of its own: ``advance_parallel`` re-cuts the ranges between windows, and
    numba's parallel lowering does not allow arrays re-bound around a prange.)"""
    for t in prange(nt):
        window_worker(t, nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr, tres,
                      td2, tcyc, tstep, err, energy, wforce, wc_ptr, wc_idx, bpos, bvel, bquat,
                      bangmom, bmass, binertia, offset, wactive, wpoint_ref, half_skin2, pair_i,
                      pair_j, pair_shear, pair_fn, pair_bonded, lp, iptr, nseg, alist, ilist,
                      flist, fgap, bdisp, dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs,
                      pos, vel, angvel, force, torque, fmag, radius, mass, inv, fixed, body,
                      pos_ref, bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius,
                      wextent, wvel, wmass, wfric, wshear, fric, dp_mode, tenf, shearf,
                      shear_limited, gravity, local_damping, dt, mof)


@njit(cache=True, nogil=True)
def advance_parallel(nthreads, rebalance_every, sched, n, pos, vel, angvel, force, torque, fmag,
                     radius, mass, fixed, body, offset, bpos, bvel, bquat, bangmom, bmass,
                     binertia, wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric,
                     wforce, wshear, pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pos_ref,
                     wpoint_ref, half_skin2, lp, iptr, inv, nseg, alist, ilist, flist, fgap, bdisp,
                     nl, bw_ptr, bw_w, wk, wc_ptr, wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf,
                     fric, dp_mode, tenf, shearf, shear_limited, gravity, local_damping, dt, mof,
                     energy, err):
    """``advance_serial`` on ``nthreads`` numba threads (ball ranges, see the module
    docstring): the same bits for any thread count."""
    nb = pos.shape[0]
    nbb = (nb + BALL_BLOCK - 1) // BALL_BLOCK
    bounds = thread_bounds(iptr, bw_ptr, nb, nthreads)
    nt = bounds.shape[0] - 1
    xlist = cross_pairs(pair_i, pair_j, bounds)
    xg, xgptr = cross_groups(xlist, pair_j, bounds)
    xbuf = np.zeros((xlist.shape[0], NX))
    xerr = np.full(nt, -1, np.int64)
    ctl = np.zeros(ctl_size(nt), np.int64)
    acc[:] = 0.0
    pe = np.zeros((nbb, 4))
    be = np.zeros((nbb, 7))
    pack_balls(pos, vel, angvel, radius, mass, inv, fixed, body, bs)
    wout = np.zeros((bw_w.shape[0], 4))
    # the largest squared displacement since the rebuild, at the start of each cycle
    # (finish_cycle writes it before it opens the next one)
    dnow = np.full(1, block_displacements(bs, pos_ref, bdisp))
    tres = np.zeros((nt, 3), np.int64)             # per range: error code, its two ids
    td2 = np.zeros(nt)
    tcyc = np.zeros((max(1, rebalance_every), nt), np.int64)   # time of each range
    tstep = np.zeros(max(1, rebalance_every), np.int64)        # time of each cycle
    every = rebalance_every if nt > 1 else 0
    if nl[2]:
        classify(pair_i, pair_j, pair_shear, pair_fn, pair_bonded, bs, pos_ref, iptr, alist,
                 ilist, flist, fgap, bdisp, nseg)
        nl[2] = 0
    energy[2] -= 0.25 * dt * contacts_dashpot_power(      # (as advance_serial)
        pair_i, pair_j, pair_shear, pair_bonded, iptr, alist, nseg, bs, lp, fric, dp_mode, tenf,
        shearf, shear_limited, wout, wc_ball, bw_w, wk, wkind, wpoint, wdir, wradius, wextent,
        wvel, wfric, False, dt)
    xlist0 = np.zeros(0, np.int64)                 # (serial cycles: no cross pairs)
    xbuf0 = np.zeros((0, NX))
    # the schedule, carried from call to call in sched (see PROBE_SERIAL):
    par = sched[0] == 0.0                          # this window's cycles in parallel?
    med_par = sched[1]                             # median cycle time of the last
    med_ser = sched[2]                             # ... parallel / serial window
    nwin = np.int64(sched[3])                      # windows since the last serial one
    nser = np.int64(sched[4])                      # serial windows in a row
    backoff = max(1, np.int64(sched[5]))           # ... before the threads are tried again
    probe = max(PROBE_SERIAL, np.int64(sched[6]))  # parallel windows between serial ones
    nslow = 0                                      # slow parallel cycles in this window
    wstart = 0                                     # first cycle of this window
    done = 0
    need = NEED_NONE
    s = 0
    while s < n:
        if nl[2]:
            classify(pair_i, pair_j, pair_shear, pair_fn, pair_bonded, bs, pos_ref, iptr, alist,
                     ilist, flist, fgap, bdisp, nseg)
            nl[2] = 0
        if par:
            # the rest of this window on the threads, in one parallel region
            s0 = s
            s1 = n if every <= 0 else min(n, wstart + every)
            ctl[:] = 0
            xerr[:] = -1
            ctl[C_NSLOW] = nslow
            ctl[C_DONE] = s
            ctl[C_OPEN] = 1
            ctl[C_TSTART] = cycle_counter()
            window_parallel(nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr,
                            xerr, tres, td2, tcyc, tstep, err, energy, wforce, wc_ptr,
                            wc_idx, bpos, bvel, bquat, bangmom, bmass, binertia, offset,
                            wactive, wpoint_ref, half_skin2, pair_i, pair_j, pair_shear,
                            pair_fn, pair_bonded, lp, iptr, nseg, alist, ilist, flist, fgap, bdisp,
                            dnow, lbuf, nwbuf, gbuf, xlist, xbuf, acc, pe, be, bs, pos, vel,
                            angvel,
                            force, torque, fmag, radius, mass, inv, fixed, body, pos_ref,
                            bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius,
                            wextent, wvel, wmass, wfric, wshear, fric, dp_mode, tenf,
                            shearf, shear_limited, gravity, local_damping, dt, mof)
            nslow = ctl[C_NSLOW]
            st = ctl_stats(nt)
            for c in range(4):
                sched[SCHED_PAR + c] += ctl[st + c]
            sched[SCHED_PAR + 4] += nt * ctl[st]
            if ctl[C_ECODE] != 0:
                unpack_balls(bs, pos, vel, angvel)
                return ctl[C_DONE], NEED_NONE
            need = ctl[C_NEED]
            done = ctl[C_DONE]
        else:
            # the whole sweep on this thread, as advance_serial: the same bits
            c_start = cycle_counter()
            final = s == n - 1
            nl[0] += 1
            changes, d2max, ecode, e1, e2 = range_step(
                0, nb, nb, final, dnow[0], pair_i, pair_j, pair_shear, pair_fn, pair_bonded, lp,
                iptr, nseg, alist, ilist, flist, fgap, bdisp, lbuf, nwbuf, gbuf, xlist0, xbuf0,
                acc, pe, be, bs, pos, vel, angvel, force, torque, fmag, radius, mass, inv, fixed,
                body, pos_ref, bw_ptr, bw_w, wk, wc_ball, wout, wkind, wpoint, wdir, wradius,
                wextent, wvel, wmass, wfric, wshear, fric, dp_mode, tenf, shearf, shear_limited,
                gravity, local_damping, dt, mof)
            if ecode != 0:
                err[0] = ecode
                err[1] = e1
                err[2] = e2
                if ecode == ERR_OVERLAP:
                    unpack_balls(bs, pos, vel, angvel)
                    return s, NEED_NONE
            wsum = final or ecode != 0             # the walls' forces (see _finish_step)
            need, dnow[0] = _finish_step(energy, pe, be, wforce, wc_ptr, wc_idx, wout, wkind,
                                         bpos, bvel, bquat, bangmom, bmass, binertia, pos,
                                         vel, angvel, force, torque, body, offset, pos_ref,
                                         wpoint, wvel, wmass, wactive, wpoint_ref, gravity,
                                         local_damping, dt, half_skin2, d2max, bs, bdisp, wsum)
            if ecode != 0:
                unpack_balls(bs, pos, vel, angvel)
                return s, NEED_NONE
            tstep[(s - wstart) % tstep.shape[0]] = cycle_counter() - c_start
            sched[SCHED_SER] += 1
            sched[SCHED_SER + 1] += tstep[(s - wstart) % tstep.shape[0]]
            done = s + 1
        s = done
        if need != NEED_NONE:
            break
        if every > 0 and par and nslow >= SLOW_ABORT:
            # a stalled thread: serial again at once, not at the end of the window
            par = False
            nwin = 0
            nser = 0
            nslow = 0
            backoff = min(2 * backoff, MAX_SERIAL)
            med_par = 2.0 * med_ser
            wstart = done
        elif every > 0 and done - wstart >= every:
            wstart = done
            nslow = 0
            # end of a window: the threads' cut, and parallel or serial for the next one
            med = np.median(tstep.astype(np.float64))
            if med <= 0.0:
                par = True                         # no cycle counter: always parallel
            elif par:
                med_par = med
                nwin += 1
                changed, nbnd = rebalance(bounds, tcyc, iptr, bw_ptr, nb)
                if changed:
                    nl[1] += 1                     # (counted: Simulation.n_rebalances)
                    bounds = nbnd
                    xlist = cross_pairs(pair_i, pair_j, bounds)
                    xg, xgptr = cross_groups(xlist, pair_j, bounds)
                    xbuf = np.zeros((xlist.shape[0], NX))
                # a serial window: the first time, every `probe` windows, and when
                # the threads are slower than one (a vCPU taken by other processes)
                if med_ser == 0.0 or nwin >= probe or med_par > med_ser:
                    par = False
                    nwin = 0
                    if med_par > med_ser > 0.0:
                        backoff = min(2 * backoff, MAX_SERIAL)
                    nser = 0
            else:
                med_ser = med
                nser += 1
                if med_par == 0.0 or med_par < med_ser:
                    par = True                     # the threads are faster (or untried):
                    backoff = 1                    # ... the next serial window later
                    probe = min(2 * probe, PROBE_SERIAL_MAX)
                else:
                    probe = PROBE_SERIAL
                    if nser >= backoff:
                        par = True                 # try the threads again
    sched[0] = 0.0 if par else 1.0
    sched[1] = med_par
    sched[2] = med_ser
    sched[3] = nwin
    sched[4] = nser
    sched[5] = backoff
    sched[6] = probe
    if done > 0:
        energy[2] += 0.25 * dt * contacts_dashpot_power(
            pair_i, pair_j, pair_shear, pair_bonded, iptr, alist, nseg, bs, lp, fric, dp_mode,
            tenf, shearf, shear_limited, wout, wc_ball, bw_w, wk, wkind, wpoint, wdir, wradius,
            wextent, wvel, wfric, True, dt)
        energy[1] = strain_energy(pair_i, pair_j, pair_fn, pair_shear, radius, lp, wout,
                                  wc_ball, bw_w, wk, wshear)
    unpack_balls(bs, pos, vel, angvel)
    return done, need
