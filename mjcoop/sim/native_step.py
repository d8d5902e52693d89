"""The compiled controller interface: a controller's step as a C function that the loop's
compiled tick calls.

A run with a compiled controller and the model's actuator blocks so spends no Python
between two physics calls.

A controller that offers one returns ``(address, context)`` from
:meth:`mjcoop.sim.controller.Controller.native_step`: ``address`` is a numba ``@cfunc``
of :data:`SIGNATURE`, ``context`` an ``int64`` array the controller owns (the addresses
and sizes of its own state arrays, kept alive by it for the run). The loop calls it every
controller period as ``f(sensors, commands, signals, context)``:

* ``sensors``: ``float64[N_SENSORS]``, the :class:`mjcoop.sim.controller.Sensors`
  snapshot as a vector (the ``S_*`` slots below; ``S_FAULT`` is 0.0 or 1.0);
* ``commands``: ``float64[N_COMMANDS]``, the :class:`~mjcoop.sim.controller.Commands`
  it writes (the ``K_*`` slots; a NaN caliper pressure: the booster line); a step whose
  kernel raises catches it (``try``/``except`` in the cfunc) and sets ``K_ERROR``, and the
  run stops with an error naming the controller and the time (a cfunc cannot raise: numba
  would print the exception and go on);
* ``signals``: the controller's ``signals`` vector.

The compiled step must do exactly what the controller's Python ``step`` does with the
same snapshot: the loop takes the Python path whenever a run needs Python between steps
(a realtime pacer, a live view, a booster other than the model's, a ``step`` replaced
on the instance or overridden by a subclass), and tests/sim/test_native_tick.py compares
the two paths' traces bitwise.
"""

from __future__ import annotations

import numba
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

# sensors
S_WHEEL = 0  # 4: wheel speeds, rad/s
S_MOTOR = 4  # 4: motor torques at the rotor, N m
S_BOOSTER = 8  # booster pressure, Pa
S_ACCEL = 9  # longitudinal acceleration, m/s^2
S_YAW = 10  # yaw rate, rad/s
S_STEER = 11  # road-wheel steering angle, rad
S_DEMAND = 12  # demanded deceleration, m/s^2
S_PEDAL = 13  # pedal pressure, Pa
S_FAULT = 14  # booster fault, 0.0 / 1.0
S_REGEN = 15  # regenerative power limit per motor, W
S_TIME = 16  # the controller's time argument, s
N_SENSORS = 17
# commands
K_BOOSTER = 0  # booster pressure command, Pa
K_CALIPER = 1  # 4: caliper pressures, Pa (NaN: the booster line)
K_MOTOR = 5  # 4: motor torque commands at the rotor, N m
K_ERROR = 9  # the step set it non-zero: it raised (numba cannot carry the exception out)
N_COMMANDS = 10

_F64P = types.CPointer(types.float64)
SIGNATURE = types.void(_F64P, _F64P, _F64P, types.CPointer(types.int64))
"""``void step(double *sensors, double *commands, double *signals, int64_t *context)``"""


def compile_step(py_func):
    """``py_func`` as a cached ``@cfunc`` of :data:`SIGNATURE` (compiled, or loaded from
    numba's cache, when first asked for: not at import)."""
    return numba.cfunc(SIGNATURE, cache=True)(py_func)


@intrinsic
def call_step(typingctx, address, sensors, commands, signals, context):
    """Call the compiled step at ``address`` on four C-contiguous arrays (from compiled
    code: the tick)."""
    sig = types.void(address, sensors, commands, signals, context)

    def codegen(cgctx, builder, signature, args):
        f64p = ir.DoubleType().as_pointer()
        i64p = ir.IntType(64).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [f64p, f64p, f64p, i64p])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        ptrs = []
        for ty, val in zip(signature.args[1:], args[1:]):
            ptrs.append(cgctx.make_array(ty)(cgctx, builder, val).data)
        builder.call(fn, ptrs)
        return cgctx.get_dummy_value()

    return sig, codegen
