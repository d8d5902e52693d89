"""How a compiled MuJoCo callback finds its run's arrays without Python and without a
stale cache.

MuJoCo calls a C callback as ``f(const mjModel*, mjData*)``: nothing else. A numba
``@cfunc`` installed through ``mujoco.set_mjcb_*`` (a ctypes function pointer: MuJoCo's
bindings then call it directly, no Python per call) must find the run's own buffers
(tyre state, recorder, MjData's arrays) somewhere. Baking their addresses, or an offset
inside MuJoCo's structs, into the compiled code would force a compilation per process or
leave a numba cache that is wrong for another MuJoCo build. Instead:

* one process-wide **context slot**, an ``int64`` that Python owns, is made known to the
  JIT linker under a fixed symbol name (:data:`SLOT_SYMBOL`, ``llvmlite``'s
  ``add_symbol``). Compiled code refers to it by name, so the cached object code is linked
  to this process's slot whenever it is loaded; the slot holds the address of the active
  run's context array (a table of addresses and sizes the run fills at set-up);
* the one scalar the callback needs from ``mjData`` itself, ``time``, is found at run
  time (:func:`time_address`): its offset is measured on the live struct, not compiled in.

Only one run at a time may own the slot (MuJoCo's callbacks are process-global anyway;
see mjcoop.sim.callback.exclusive).
"""

from __future__ import annotations

import ctypes

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

SLOT_SYMBOL = "mjcoop_native_callback_context_v1"
"""The symbol the compiled callbacks load their context's address from."""
_SLOT = ctypes.c_int64(0)
llvm.add_symbol(SLOT_SYMBOL, ctypes.addressof(_SLOT))


@intrinsic
def context_address(typingctx):
    """The slot's value (0: no run active), read from the symbol at each call."""
    sig = types.int64()

    def codegen(context, builder, signature, args):
        mod = builder.module
        gv = mod.globals.get(SLOT_SYMBOL)
        if gv is None:
            # an external declaration: resolved by name when the code is linked
            gv = ir.GlobalVariable(mod, ir.IntType(64), name=SLOT_SYMBOL)
            gv.linkage = "external"
        return builder.load(gv)

    return sig, codegen


@intrinsic
def f64_ptr(typingctx, addr):
    """An address as a ``float64*`` (for ``numba.carray``)."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

    return sig, codegen


@intrinsic
def i64_ptr(typingctx, addr):
    """An address as an ``int64*`` (for ``numba.carray``)."""
    sig = types.CPointer(types.int64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.IntType(64).as_pointer())

    return sig, codegen


def _array_at(dtype, ndim):
    arrty = types.Array(dtype, ndim, "C")

    def typer(typingctx, addr, shape):
        if not isinstance(shape, types.UniTuple) or shape.count != ndim:
            return None
        sig = arrty(types.int64, shape)

        def codegen(context, builder, signature, args):
            from numba.core import cgutils  # lazy: only while numba compiles
            from numba.np.arrayobj import make_array, populate_array

            addr_v, shape_v = args
            ary = make_array(arrty)(context, builder)
            itemsize = context.get_constant(types.intp, context.get_abi_sizeof(
                context.get_data_type(dtype)))
            dims = [builder.sext(v, ir.IntType(64)) if v.type.width < 64 else v
                    for v in cgutils.unpack_tuple(builder, shape_v, ndim)]
            strides = [itemsize] * ndim
            for i in range(ndim - 2, -1, -1):  # C order
                strides[i] = builder.mul(strides[i + 1], dims[i + 1])
            data = builder.inttoptr(addr_v, context.get_data_type(dtype).as_pointer())
            populate_array(ary, data=data, shape=cgutils.pack_array(builder, dims),
                           strides=cgutils.pack_array(builder, strides), itemsize=itemsize,
                           meminfo=None)
            return ary._getvalue()

        return sig, codegen

    typer.__name__ = f"array_at_{dtype}_{ndim}d"
    return intrinsic(typer)


f64_array_1d = _array_at(types.float64, 1)
f64_array_2d = _array_at(types.float64, 2)
i64_array_1d = _array_at(types.int64, 1)
"""``X(address, shape)``: a C-ordered array view of memory that Python owns (what
``numba.carray`` makes, at a fraction of its compile time)."""


@intrinsic
def address_of(typingctx, ptr):
    """A ``void*`` callback argument as an integer, to compare with the context's."""
    sig = types.int64(types.voidptr)

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))

    return sig, codegen


def set_context(address: int) -> int:
    """Point the slot at a context array's data (0: none); returns the previous value."""
    prev = _SLOT.value
    _SLOT.value = int(address)
    return prev


def get_context() -> int:
    return _SLOT.value


_time_offset: list[int | None] = [None]
_MAX_WORDS = 1 << 17
"""How far (in 8-byte words) to look for the ``qpos`` pointer in ``mjData``; MuJoCo 4.1
has it about 22,000 words in, behind the solver statistics."""


def _find_time_offset(d) -> int:
    base = int(d._address)
    qpos = int(d.qpos.ctypes.data)
    # mjData's header (where ``time`` is) ends where its array pointers begin, the first
    # of them ``qpos``: search only inside the struct, in small reads
    end = None
    chunk = 128
    for start in range(0, _MAX_WORDS, chunk):
        words = np.ctypeslib.as_array((ctypes.c_int64 * chunk).from_address(base + 8 * start))
        hit = np.flatnonzero(words == qpos)
        if hit.size:
            end = start + int(hit[0])
            break
    if end is None:
        raise RuntimeError("mjcoop.plant.native: cannot find qpos in mjData")
    head = np.ctypeslib.as_array((ctypes.c_double * end).from_address(base))
    keep = d.time
    found = None
    try:
        for probe in (1234.5678901234567, -8765.4321098765431):
            d.time = probe
            hits = set(np.flatnonzero(head == probe).tolist())
            found = hits if found is None else found & hits
    finally:
        d.time = keep
    if not found or len(found) != 1:
        raise RuntimeError("mjcoop.plant.native: cannot find time in mjData")
    return 8 * found.pop()


def time_address(d) -> int:
    """The address of ``d.time`` (``mjData.time``), measured on the live struct once per
    process and checked against the value on every call."""
    off = _time_offset[0]
    if off is None or ctypes.c_double.from_address(int(d._address) + off).value != d.time:
        off = _time_offset[0] = _find_time_offset(d)
    return int(d._address) + off
