"""Borrowed views of arrays for the compiled loop: the same data, no reference counting.

numba counts the references of every array it hands to a function (also inside a record such
as the ``Estimator``), inlined or not: an atomic increment and decrement, about 12-14 ns an
array (``benchmarks/README.md``).  The loop hands its records and state to the filter steps
at every step, some 60 arrays a step, so that this traffic cost more than the filters' math.

:func:`lend` returns its argument with every array in it (in nested tuples and records too)
replaced by a view of the same data that holds no reference (a null meminfo): numba's
reference operations on it are a null test.  Such a view is valid only while its owner
lives, so the loop lends only what its caller holds for the whole call: its arguments
(the inputs, the state, the log), never an array it allocates itself.
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.core.extending import intrinsic


def _lent(context, builder, typ, value):
    """``value`` of numba type ``typ`` with the meminfo and parent of each array nulled."""
    if isinstance(typ, types.Array):
        view = cgutils.create_struct_proxy(typ)(context, builder, value=value)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()
    if isinstance(typ, types.BaseTuple):
        items = [
            _lent(context, builder, item, builder.extract_value(value, i))
            for i, item in enumerate(typ.types)
        ]
        return context.make_tuple(builder, typ, items)
    return value


@intrinsic
def lend(typingctx, value):
    """A borrowed copy of ``value``: an array, or a tuple or record holding arrays.

    Parameters
    ----------
    value : ndarray, tuple or NamedTuple
        Held by the caller for as long as the result is used.

    Returns
    -------
    same type as ``value``
        The same scalars, and views of the same array data that hold no reference: writes
        through them are the owner's.
    """

    def codegen(context, builder, signature, args):
        return _lent(context, builder, signature.args[0], args[0])

    return value(value), codegen
