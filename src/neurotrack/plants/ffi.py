"""Calling a C function by its address from compiled code.

The MuJoCo plant steps its physics from inside the compiled loop.  numba can call a
ctypes function, but a function that holds one as a global cannot be cached; passing the
address as a plain integer and calling through it keeps the whole loop cacheable.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def call_pp(typingctx, fn, a, b):
    """Call ``void fn(void *a, void *b)``, every argument given as an integer address.

    The caller guarantees that ``fn`` is the address of such a function and that ``a`` and
    ``b`` point to live objects it accepts (e.g. ``mj_step(const mjModel*, mjData*)``).
    """
    if not all(isinstance(x, types.Integer) for x in (fn, a, b)):
        return None

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
        return context.get_dummy_value()

    return types.void(fn, a, b), codegen
