"""The fast kernels' cycles on numba threads: ``advance_parallel``, the same bits as
``serial.advance_serial`` for any thread count.

The balls are cut into T ranges of whole blocks (``thread_bounds``); thread t owns the
pairs whose first ball i is in its range, and its balls. A pair whose second ball j lies
in a later range ("cross" pair, ``cross_pairs``) is computed, in ascending index, by the
thread of j's range before that range starts (``sweep.cross_group``): its contribution to
j is scattered then (it precedes every other term of j's sum, as its pair index is below
all of j's own pairs) and kept for i, whose thread waits for it (if it is not done yet)
before the first block that needs it. Each range then runs ``sweep.range_step``, touching
no ball outside it: the very same code and summation order as the serial sweep.

One parallel region per window of cycles (``window_parallel``; the threads meet once per
cycle through atomic counters, and a range not yet taken when a thread is done with its
own is done by that thread). Since no bit depends on where the cuts are, on which thread
does what, nor on whether a cycle runs in parallel at all, the schedule adapts to the
machine: the cuts move every ``Simulation.rebalance_every`` cycles from the measured time
of each range (``rebalance``), and a window runs serially when the threads measure slower
than one thread (a vCPU taken by another process; see PROBE_SERIAL).
"""
import numpy as np
from numba import njit, prange

from .bundles import Window
from .contact_lists import BALL_BLOCK, block_displacements, classify, pack_balls
from .forces import ERR_OVERLAP
from .intrinsics import atomic_add, atomic_cas, atomic_load, atomic_store, cpu_relax, cycle_counter
from .rolling import fast_rolling
from .serial import (
    NEED_NONE,
    close_call,
    contacts_dashpot_power,
    finish_step,
    pebble_start,
    serial_cycle,
    unpack_state,
)
from .sweep import NX, cross_group, range_step

# Threads on a shared machine: a cycle in parallel lasts as long as its slowest range,
# and a thread whose vCPU is taken by another process stalls the cycle for a whole time
# slice. So advance_parallel times its cycles (windows of Simulation.rebalance_every
# cycles, medians), runs a window serially now and then (ever more rarely while the
# threads win) and whenever the threads are slower than that serial window was, and then
# stays serial for 1, 2, 4, ... MAX_SERIAL windows before it tries the threads again; a
# parallel window with SLOW_ABORT cycles slower than two serial ones ends at once. Serial
# or parallel, the bits are the same.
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

# A parallel window: one numba parallel region runs the cycles of a window (up to
# Simulation.rebalance_every of them), not one region per cycle (starting and joining a
# region costs a noticeable part of a cycle: benchmarks/RUNS.md, runs M - Q), and the
# cross pairs' law runs on the threads, not serially before the ranges. The threads hand
# work to each other through ``ctl`` (int64 slots, one cache line each):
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
def ensure_group(g, stamp, win, pairs, law, bs, dt, mof, acc, final):
    """Cross group g of this cycle done when this returns: computed here if no thread has
    claimed it yet, else waited for (its law never waits for anything). win: the window's
    bundles.Window."""
    (nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, _xg, xgptr, _xerr, tres, td2, tcyc, tstep,
     dnow, _xlist, _xbuf, pe, be, wout) = win
    g0 = xgptr[g]
    g1 = xgptr[g + 1]
    if g1 <= g0:
        return
    if claim(ctl, C_RANGES + 8 * (nt + g), stamp):
        bad = cross_group(win.xlist, win.xg, g0, g1, win.xbuf, pairs, law, bs, dt, mof, acc,
                          final)
        win.xerr[g] = bad
        if bad >= 0:
            atomic_store(ctl, C_ABORT, 1)
        atomic_store(ctl, C_RANGES + 8 * (2 * nt + g), stamp)
    else:
        while atomic_load(ctl, C_RANGES + 8 * (2 * nt + g)) < stamp:
            cpu_relax()


@njit(cache=True)
def run_range(t, stamp, slot, final, win, balls, walls, pairs, sc, law, control):
    """Range t of a cycle: its cross group first (the law of the pairs into its balls j,
    which precedes their own terms), then ``range_step`` over its balls up to the first
    block with a cross pair of its own (xbuf), the later ranges' groups, and the rest."""
    c0 = cycle_counter()
    (nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr, _tres, _td2, _tcyc, tstep,
     dnow, xlist, xbuf, pe, be, wout) = win
    pair_i = pairs.i
    bs = sc.bs
    acc = sc.acc
    dt = control.dt
    mof = control.max_overlap_fraction
    lo = bounds[t]
    hi = bounds[t + 1]
    if t > 0:
        ensure_group(t, stamp, win, pairs, law, bs, dt, mof, acc, final)
    d2max = 0.0
    ecode = 0
    e1 = 0
    e2 = 0
    if atomic_load(ctl, C_ABORT) == 0:
        xb = hi
        x0 = np.searchsorted(xlist, sc.iptr[lo])
        if x0 < xlist.shape[0] and pair_i[xlist[x0]] < hi:
            xb = max(lo, (pair_i[xlist[x0]] // BALL_BLOCK) * BALL_BLOCK)
        _, d2max, ecode, e1, e2 = range_step(lo, xb, hi, final, dnow[0], xlist, xbuf, pe, be,
                                             wout, balls, walls, pairs, sc, law, control)
        if ecode != ERR_OVERLAP and xb < hi:
            for g in range(t + 1, nt):
                ensure_group(g, stamp, win, pairs, law, bs, dt, mof, acc, final)
            if atomic_load(ctl, C_ABORT) == 0:
                _, d2, ec2, f1, f2 = range_step(xb, hi, hi, final, dnow[0], xlist, xbuf, pe, be,
                                                wout, balls, walls, pairs, sc, law, control)
                d2max = max(d2max, d2)
                if ecode == 0:
                    ecode = ec2
                    e1 = f1
                    e2 = f2
    win.tres[t, 0] = ecode
    win.tres[t, 1] = e1
    win.tres[t, 2] = e2
    win.td2[t] = d2max
    win.tcyc[slot, t] = cycle_counter() - c0


@njit(cache=True)
def finish_cycle(s, stamp, slot, final, win, err, energy, balls, clumps, walls, pairs, sc, law,
                 control):
    """The serial end of cycle s (as the serial loop: errors, finish_step), then the next
    cycle opened (its rolling pass first, rolling.py) or the window stopped."""
    (nt, s0, _s1, n, _every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr, tres, td2, tcyc, tstep,
     dnow, xlist, xbuf, _pe, _be, _wout) = win
    pair_i = pairs.i
    pair_j = pairs.j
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
    wsum = final or ecode != 0                     # the walls' forces (see finish_step)
    need, dnow[0] = finish_step(energy, win.pe, win.be, win.wout, d2max, wsum, balls, clumps,
                                walls, sc, control)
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
    if need != NEED_NONE or done >= win.s1 or (win.every > 0 and nslow >= SLOW_ABORT):
        ctl[C_NEED] = need
        atomic_store(ctl, C_STOP, 1)
    else:
        ctl[C_TSTART] = cycle_counter()
        if law.rolling:
            fast_rolling(pairs, balls, walls, sc, law, control.dt, energy)
        atomic_store(ctl, C_OPEN, stamp + 1)


@njit(cache=True)
def window_worker(me, win, err, energy, balls, clumps, walls, pairs, sc, law, control):
    """One thread's part of a window: each cycle, its own range, then any not yet taken."""
    (nt, s0, _s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr, tres, td2, tcyc, tstep,
     dnow, xlist, xbuf, pe, be, wout) = win
    for s in range(s0, win.s1):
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
            run_range(t, stamp, slot, final, win, balls, walls, pairs, sc, law, control)
            if atomic_add(ctl, C_NDONE, 1) == stamp * nt - 1:
                finish_cycle(s, stamp, slot, final, win, err, energy, balls, clumps, walls,
                             pairs, sc, law, control)


@njit(cache=True, parallel=True)
def window_parallel(win, err, energy, balls, clumps, walls, pairs, sc, law, control):
    """The parallel region of a window: ``window_worker`` on each of the win.nt numba
    threads. (A function of its own: ``advance_parallel`` re-cuts the ranges between
    windows, and numba's parallel lowering does not allow arrays re-bound around a
    prange.)"""
    nt = win.nt
    for t in prange(nt):
        window_worker(t, win, err, energy, balls, clumps, walls, pairs, sc, law, control)


@njit(cache=True, nogil=True)
def advance_parallel(nthreads, rebalance_every, sched, n, balls, clumps, walls, pairs, sc, law,
                     control, energy, err):
    """``advance_serial`` on ``nthreads`` numba threads (ball ranges, see the module
    docstring): the same bits for any thread count. The bundles as advance_serial's."""
    (pos, vel, angvel, force, torque, fmag, _radius, _mass, inertia, _fixed, _body, offset,
     pos_ref) = balls
    pair_i = pairs.i
    pair_j = pairs.j
    (wpoint_ref, iptr, _inv, _nseg, _alist, _ilist, _flist, _fgap, bdisp, nl, bw_ptr, _bw_w, _wk,
     wc_ptr, wc_idx, _wc_ball, bs, _acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    dt = control.dt
    nb = pos.shape[0]
    nbb = (nb + BALL_BLOCK - 1) // BALL_BLOCK
    bounds = thread_bounds(iptr, bw_ptr, nb, nthreads)
    nt = bounds.shape[0] - 1
    xlist = cross_pairs(pair_i, pair_j, bounds)
    xg, xgptr = cross_groups(xlist, pair_j, bounds)
    xbuf = np.zeros((xlist.shape[0], NX))
    xerr = np.full(nt, -1, np.int64)
    ctl = np.zeros(ctl_size(nt), np.int64)
    sc.acc[:] = 0.0
    pe = np.zeros((nbb, 4))
    be = np.zeros((nbb, 7))
    pack_balls(pos, vel, angvel, balls.radius, balls.mass, sc.inv, balls.fixed, balls.body, bs)
    pebble_start(balls, clumps, sc)
    wout = np.zeros((sc.bw_w.shape[0], 4))
    # the largest squared displacement since the rebuild, at the start of each cycle
    # (finish_cycle writes it before it opens the next one)
    dnow = np.full(1, block_displacements(bs, pos_ref, bdisp))
    tres = np.zeros((nt, 3), np.int64)             # per range: error code, its two ids
    td2 = np.zeros(nt)
    tcyc = np.zeros((max(1, rebalance_every), nt), np.int64)   # time of each range
    tstep = np.zeros(max(1, rebalance_every), np.int64)        # time of each cycle
    every = rebalance_every if nt > 1 else 0
    if nl[2]:
        classify(pair_i, pair_j, pairs.shear, pairs.fn, pairs.bonded, bs, pos_ref, iptr,
                 sc.alist, sc.ilist, sc.flist, sc.fgap, bdisp, sc.nseg)
        nl[2] = 0
    energy[2] -= 0.25 * dt * contacts_dashpot_power(      # (as advance_serial)
        pairs, sc, law, wout, walls, False, dt)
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
            classify(pair_i, pair_j, pairs.shear, pairs.fn, pairs.bonded, bs, pos_ref, iptr,
                     sc.alist, sc.ilist, sc.flist, sc.fgap, bdisp, sc.nseg)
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
            win = Window(nt, s0, s1, n, every, wstart, med_ser, ctl, bounds, xg, xgptr, xerr,
                         tres, td2, tcyc, tstep, dnow, xlist, xbuf, pe, be, wout)
            if law.rolling:                        # the window's first cycle (rolling.py)
                fast_rolling(pairs, balls, walls, sc, law, dt, energy)
            window_parallel(win, err, energy, balls, clumps, walls, pairs, sc, law, control)
            nslow = ctl[C_NSLOW]
            st = ctl_stats(nt)
            for c in range(4):
                sched[SCHED_PAR + c] += ctl[st + c]
            sched[SCHED_PAR + 4] += nt * ctl[st]
            if ctl[C_ECODE] != 0:
                unpack_state(bs, balls, clumps)
                return ctl[C_DONE], NEED_NONE
            need = ctl[C_NEED]
            done = ctl[C_DONE]
        else:
            # the whole sweep on this thread, as advance_serial: the same bits
            c_start = cycle_counter()
            nl[0] += 1
            ok, need, d2 = serial_cycle(s == n - 1, dnow[0], xlist0, xbuf0, pe, be, wout, balls,
                                        clumps, walls, pairs, sc, law, control, energy, err)
            dnow[0] = d2
            if not ok:
                unpack_state(bs, balls, clumps)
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
        close_call(energy, pairs, balls, walls, sc, law, wout, dt)
    unpack_state(bs, balls, clumps)
    return done, need
