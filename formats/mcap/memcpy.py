"""``copy_bytes``: memcpy between numpy byte arrays inside numba kernels.

numba lowers a slice assignment such as ``out[a:a + n] = buf[b:b + n]`` to a generic element
loop that costs tens of nanoseconds per call, which dominates when copying millions of
fields of 4 to 72 bytes. This intrinsic emits LLVM's ``memcpy`` instead (measured: 3-4x
faster kernels), and unlike a ctypes call it keeps the kernels cacheable.

It does no bounds checking: callers pass offsets they have checked.
"""

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def copy_bytes(typingctx, dst, dst_offset, src, src_offset, nbytes):
    """Copy ``nbytes`` from ``src``'s data + ``src_offset`` to ``dst``'s data + ``dst_offset``.

    Offsets are in bytes from the start of each array's buffer (use ``row * a.strides[0]``
    for a row of a 2-D array).
    """
    sig = types.void(dst, types.intp, src, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        d, d_off, s, s_off, n = args
        d_arr = context.make_array(signature.args[0])(context, builder, d)
        s_arr = context.make_array(signature.args[2])(context, builder, s)
        d_ptr = builder.gep(builder.bitcast(d_arr.data, cgutils.voidptr_t), [d_off])
        s_ptr = builder.gep(builder.bitcast(s_arr.data, cgutils.voidptr_t), [s_off])
        cgutils.raw_memcpy(builder, d_ptr, s_ptr, n, context.get_constant(types.intp, 1))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def copy_from_address(typingctx, dst, dst_offset, address, nbytes):
    """Copy ``nbytes`` from the memory at ``address`` (an integer) to ``dst``'s data + ``dst_offset``.

    For kernels that read from a varying number of arrays: the caller passes their data
    addresses (``a.ctypes.data``) as one integer array, instead of a numba typed List whose
    methods are compiled again in every process (about 1 s), and keeps the arrays alive.
    """
    sig = types.void(dst, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        d, d_off, addr, n = args
        d_arr = context.make_array(signature.args[0])(context, builder, d)
        d_ptr = builder.gep(builder.bitcast(d_arr.data, cgutils.voidptr_t), [d_off])
        s_ptr = builder.inttoptr(addr, cgutils.voidptr_t)
        cgutils.raw_memcpy(builder, d_ptr, s_ptr, n, context.get_constant(types.intp, 1))
        return context.get_dummy_value()

    return sig, codegen
