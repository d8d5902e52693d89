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
from numba.core.registry import CPUDispatcher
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


def _populate(context, builder, arrty, addr_v, dims):
    """The C-ordered array ``arrty`` at address ``addr_v`` (an int64 value) with the int64
    values ``dims`` as its shape, no meminfo (memory that Python owns)."""
    from numba.core import cgutils  # lazy: only while numba compiles
    from numba.np.arrayobj import make_array, populate_array

    dtype = arrty.dtype
    ary = make_array(arrty)(context, builder)
    itemsize = context.get_constant(types.intp, context.get_abi_sizeof(
        context.get_data_type(dtype)))
    strides = [itemsize] * arrty.ndim
    for i in range(arrty.ndim - 2, -1, -1):  # C order
        strides[i] = builder.mul(strides[i + 1], dims[i + 1])
    data = builder.inttoptr(addr_v, context.get_data_type(dtype).as_pointer())
    populate_array(ary, data=data, shape=cgutils.pack_array(builder, dims),
                   strides=cgutils.pack_array(builder, strides), itemsize=itemsize,
                   meminfo=None)
    return ary._getvalue()


def _array_at(dtype, ndim):
    arrty = types.Array(dtype, ndim, "C")

    def typer(typingctx, addr, shape):
        if not isinstance(shape, types.UniTuple) or shape.count != ndim:
            return None
        sig = arrty(types.int64, shape)

        def codegen(context, builder, signature, args):
            from numba.core import cgutils  # lazy: only while numba compiles

            addr_v, shape_v = args
            dims = [builder.sext(v, ir.IntType(64)) if v.type.width < 64 else v
                    for v in cgutils.unpack_tuple(builder, shape_v, ndim)]
            return _populate(context, builder, arrty, addr_v, dims)

        return sig, codegen

    typer.__name__ = f"array_at_{dtype}_{ndim}d"
    return intrinsic(typer)


def array_in_table(dtype, ndim, base, stride):
    """``X(table, i)``: the array whose address and shape an ``int64`` table holds at
    ``table[base + stride * i]`` (the address) and the ``ndim`` slots after it (the
    shape), for a non-negative ``i``. One intrinsic where an inlined helper of
    :func:`f64_array_1d` would be copied, re-analysed and typed at each of its uses
    (about 2 s of the compiled tick's cold compile)."""
    arrty = types.Array(dtype, ndim, "C")

    def typer(typingctx, table, i):
        if not (isinstance(table, types.Array) and table.dtype == types.int64
                and table.ndim == 1 and isinstance(i, types.Integer)):
            return None
        sig = arrty(table, i)

        def codegen(context, builder, signature, args):
            table_v, i_v = args
            tab = context.make_array(signature.args[0])(context, builder, table_v)
            i64 = ir.IntType(64)
            k = builder.add(builder.mul(
                context.cast(builder, i_v, signature.args[1], types.int64),
                ir.Constant(i64, stride)), ir.Constant(i64, base))

            def slot(j):
                return builder.load(builder.gep(tab.data, [builder.add(k, ir.Constant(i64, j))]))

            return _populate(context, builder, arrty, slot(0), [slot(1 + d) for d in range(ndim)])

        return sig, codegen

    typer.__name__ = f"array_in_table_{dtype}_{ndim}d_{base}_{stride}"
    return intrinsic(typer)


f64_array_1d = _array_at(types.float64, 1)
f64_array_2d = _array_at(types.float64, 2)
i64_array_1d = _array_at(types.int64, 1)
"""``X(address, shape)``: a C-ordered array view of memory that Python owns (what
``numba.carray`` makes, at a fraction of its compile time)."""


class _CompiledOnly(CPUDispatcher):
    """A numba dispatcher without the Python entry (see :func:`compiled_only`)."""

    def __call__(self, *args, **kws):
        raise TypeError(f"{self.py_func.__qualname__} is compiled-only: call it from numba "
                        "code, or its Python-callable twin where there is one")


def compiled_only(py_func=None, **options):
    """``numba.njit`` for a kernel that only other compiled code calls: no Python entry
    and no C entry built (about two thirds of a small kernel's compile when the cache is
    cold), and not cached on its own (its compiled callers, which are, hold its code; a
    cold caller compiles it once in its process). Called from Python it raises
    TypeError (where numba would crash the process). A kernel that Python calls as well
    gets a twin for that, ``numba.njit(cache=True)(kernel.py_func)`` (``*_entry``): the
    same source, compiled apart, and only in a process whose Python calls it."""
    def wrap(f):
        return _CompiledOnly(py_func=f, locals={}, targetoptions={
            "nopython": True, "no_cpython_wrapper": True, "no_cfunc_wrapper": True,
            **options})

    return wrap if py_func is None else wrap(py_func)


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
