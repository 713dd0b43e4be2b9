"""One explicit SIMD operation for the numba kernels: how many of 16 float32 values outrank one.

Why: the ``sorted`` observation places each visible range at its rank, the number of ranges
that are larger (ties broken by position). Written as a scalar loop that is two compares and
an add per pair; LLVM does not vectorise it for the short rows of a swarm (a dozen neighbours),
since its vector loop wants 64 values at a time and leaves short rows to the scalar remainder.
``outrank`` states the vector operation itself in LLVM IR: one load of 16 lanes, compares
against the value broadcast to every lane, a lane mask, and a population count. LLVM lowers it
for whatever the CPU has (one AVX-512 compare, two AVX2 ones, or four SSE ones), so the result
is the same everywhere and only the speed differs.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

LANES = 16
"""Values compared per ``outrank`` call: a row read by it needs ``LANES`` slots of room past
its last value (they are loaded, never counted)."""


def _splat(builder, value, vec_type):
    """``value`` in every lane of a ``vec_type`` vector."""
    undef = ir.Constant(vec_type, ir.Undefined)
    first = builder.insert_element(undef, value, ir.Constant(ir.IntType(32), 0))
    zeros = ir.Constant(ir.VectorType(ir.IntType(32), vec_type.count), [0] * vec_type.count)
    return builder.shuffle_vector(first, undef, zeros)


@intrinsic
def outrank(typingctx, row, start, value, first, count):
    """The number of ``k`` in ``[start, min(start + LANES, count))`` with ``row[k] > value``, or
    ``row[k] == value`` and ``k < first``: summed over the chunks ``start = 0, LANES, ...`` of
    ``row[:count]``, the rank of ``value = row[first]`` in descending order, ties broken by
    position (each value gets a different rank). ``row``: a contiguous float32 array with at
    least ``start + LANES`` elements; ``start``, ``first``, ``count``: int64."""
    if not (
        isinstance(row, types.Array)
        and row.dtype == types.float32
        and row.ndim == 1
        and row.layout == "C"
    ):
        return None
    sig = types.int64(row, types.int64, types.float32, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        array, start, value, first, count = args
        data = context.make_array(signature.args[0])(context, builder, array).data
        f32x = ir.VectorType(ir.FloatType(), LANES)
        i64 = ir.IntType(64)
        i64x = ir.VectorType(i64, LANES)
        where = builder.bitcast(builder.gep(data, [start]), f32x.as_pointer())
        lanes = builder.load(where, align=4)
        v = _splat(builder, value, f32x)
        index = builder.add(_splat(builder, start, i64x), ir.Constant(i64x, list(range(LANES))))
        larger = builder.fcmp_ordered(">", lanes, v)
        tie = builder.and_(
            builder.fcmp_ordered("==", lanes, v),
            builder.icmp_signed("<", index, _splat(builder, first, i64x)),
        )
        inside = builder.icmp_signed("<", index, _splat(builder, count, i64x))
        hits = builder.and_(builder.or_(larger, tie), inside)
        bits = builder.zext(builder.bitcast(hits, ir.IntType(LANES)), i64)
        popcount = builder.module.declare_intrinsic("llvm.ctpop", [i64])
        return builder.call(popcount, [bits])

    return sig, codegen
