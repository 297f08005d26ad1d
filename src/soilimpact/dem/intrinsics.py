"""LLVM intrinsics for the fast kernels: a cache-line prefetch, the CPU's cycle counter,
the four atomic operations through which the threads of a window hand work to each other,
and the spin-wait hint. Nothing here touches a result: a prefetch is a hint, and the
counter and the atomics only decide which thread does what and when.
"""
import platform

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_X86 = platform.machine().lower() in ("x86_64", "amd64", "i686", "x86")   # (cpu_relax)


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
