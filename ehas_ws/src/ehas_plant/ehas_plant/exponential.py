"""The exponential of the plant kernels, in numba arithmetic that LLVM vectorises.

numba here has no SVML, so ``np.exp`` and ``math.exp`` are one libm call per value: the lane
integrator (:mod:`ehas_plant.lanes`) then left its SIMD registers four times per Stribeck curve,
and the 16 calls per period were about 40 % of a lane's plant time. :func:`exp` computes what
glibc's ``exp`` computes (glibc >= 2.28, ``sysdeps/ieee754/dbl-64/e_exp.c``: a 128-entry table
of 2^(k/128), a degree-5 polynomial, error < 0.51 ulp), in the variant that glibc selects on an
x86-64 CPU with FMA (``__exp_fma``), with the same fused multiply-adds. It has no branches, no
calls and no float-to-integer conversion, so LLVM runs it on four lanes at once (the table reads
become gathers) with the same IEEE operations as on one value: every path of the model (scalar
``advance``, lanes, ROS node) calls this one function and they stay equal bit for bit. And its
results equal glibc's on this machine bit for bit (``test_exponential``), so the model's
results did not change when it replaced ``np.exp``. On a CPU without FMA, LLVM computes the
fused multiply-adds with libm's ``fma`` (slower, same results). SVML would vectorise ``np.exp``
too, but only in vectorised loops, so the scalar paths would round differently.
"""
import math
from decimal import Decimal, localcontext

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

_JIT = dict(cache=True, error_model='numpy', nogil=True)

_TABLE_BITS = 7
_TABLE_SIZE = 1 << _TABLE_BITS
_MANTISSA_BITS = 52


def _table():
    """Tails and scale bit patterns of 2^(k/128), k = 0..127, as glibc's ``__exp_data.tab``.

    ``2^(k/128) ~= H (1 + T)`` with H the double nearest to 2^(k/128) and T the double nearest
    to the relative rest; the scale is stored as ``bits(H) - (k << 45)``, so that adding the
    reduction's integer shifted by 45 bits gives the pattern of ``2^(floor(n/128)) H``.
    """
    tails = np.empty(_TABLE_SIZE)
    scales = np.empty(_TABLE_SIZE, dtype=np.int64)
    with localcontext() as context:
        context.prec = 60
        for k in range(_TABLE_SIZE):
            power = Decimal(2) ** (Decimal(k) / _TABLE_SIZE)
            nearest = float(power)
            tails[k] = float((power - Decimal(nearest)) / Decimal(nearest))
            scales[k] = (np.float64(nearest).view(np.int64)
                         - (k << (_MANTISSA_BITS - _TABLE_BITS)))
    return tails, scales


_TAIL, _SCALE_BITS = _table()
# glibc's constants: 128 / ln 2; -ln 2 / 128 in two parts (n times the first is exact);
# 1.5 * 2^52, whose addition rounds to an integer and leaves it in the low bits of the sum's
# pattern; the polynomial exp(r) - 1 - r ~ r^2 (C2 + C3 r) + r^4 (C4 + C5 r).
_INV_LN2_N = float.fromhex('0x1.71547652b82fep0') * _TABLE_SIZE
_NEG_LN2_HI_N = float.fromhex('-0x1.62e42fefa0000p-8')
_NEG_LN2_LO_N = float.fromhex('-0x1.cf79abc9e3b3ap-47')
_SHIFT = float.fromhex('0x1.8p52')
_C2 = float.fromhex('0x1.ffffffffffdbdp-2')
_C3 = float.fromhex('0x1.555555555543cp-3')
_C4 = float.fromhex('0x1.55555cf172b91p-5')
_C5 = float.fromhex('0x1.1111167a4d017p-7')
# Biased exponents (the top 12 bits without the sign) that bound the ordinary path: below 2^-54
# exp(x) rounds to 1 + x, from 512 on the scale may leave the normal range, from 1024 on the
# result is 0 or inf.
_TOP_TINY = 0x3c9
_TOP_LARGE = 0x408
_TOP_HUGE = 0x409
_TOP_NON_FINITE = 0x7ff
# Re-biasing of the scale for large |x| (the result is then rescaled by 2^1009 or 2^-1022).
_OVERFLOW_BIAS = 1009
_UNDERFLOW_BIAS = 1022
_OVERFLOW_SCALE = 2.0 ** _OVERFLOW_BIAS
_UNDERFLOW_SCALE = 2.0 ** -_UNDERFLOW_BIAS
_SIGN_OF_INTEGER = 0x80000000


@intrinsic
def _bits(typingctx, value):
    """The bit pattern of a float64 as an int64 (an LLVM bitcast, no instruction)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.int64))
    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, bits):
    """The float64 whose bit pattern is an int64 (an LLVM bitcast, no instruction)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))
    return types.float64(types.int64), codegen


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's ``llvm.fma``: one FMA instruction, also in SIMD)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


def _table_reader(name, values, element):
    """An intrinsic ``read(index)`` that loads ``values[index]`` from a constant LLVM array.

    A numba global array would be wrapped, with reference-count calls, at every read, and a
    call inside a loop keeps LLVM from vectorising it; a load from a constant does not.
    """
    @intrinsic
    def read(typingctx, index):
        def codegen(context, builder, signature, args):
            constant = cgutils.create_constant_array(context.get_value_type(element), values)
            table = context.insert_unique_const(builder.module, name, constant)
            zero = context.get_constant(types.int64, 0)
            return builder.load(builder.gep(table, [zero, args[0]], inbounds=True))
        return element(types.int64), codegen
    return read


_tail = _table_reader('ehas_plant.exponential.tail', [float(v) for v in _TAIL], types.float64)
_scale_bits = _table_reader('ehas_plant.exponential.scale_bits',
                            [int(v) for v in _SCALE_BITS], types.int64)


@njit(inline='always', **_JIT)
def exp(x):
    """``e^x`` as glibc's ``exp`` on an FMA CPU computes it, branch-free (see the module).

    Parameters
    ----------
    x : float
        Exponent (dimensionless).

    Returns
    -------
    float
        ``e^x`` (dimensionless), error < 0.51 ulp: 0 below about -745.13 (subnormal from
        -708.4 on), inf above about 709.78, NaN for NaN, 1 for +-0.
    """
    top = (_bits(x) >> _MANTISSA_BITS) & _TOP_NON_FINITE
    # x = n ln2/128 + r, |r| <= ln2/256; n = 128 m + k; e^x = 2^m 2^(k/128) e^r.
    shifted = _fma(_INV_LN2_N, x, _SHIFT)
    n_bits = _bits(shifted)
    n = shifted - _SHIFT
    r = _fma(n, _NEG_LN2_LO_N, _fma(n, _NEG_LN2_HI_N, x))
    index = n_bits & (_TABLE_SIZE - 1)
    scale_bits = _scale_bits(index) + (n_bits << (_MANTISSA_BITS - _TABLE_BITS))
    r2 = r * r
    # 2^(k/128) e^r ~= H (1 + tail + (e^r - 1)) = scale + scale * rest
    rest = _fma(r2 * r2, _fma(r, _C5, _C4), _fma(r2, _fma(r, _C3, _C2), _tail(index) + r))
    scale = _from_bits(scale_bits)
    ordinary = _fma(scale, rest, scale)
    # 512 <= |x| < 1024, x > 0: the scale re-biased down, the result scaled up (may be inf).
    high_scale = _from_bits(scale_bits - (_OVERFLOW_BIAS << _MANTISSA_BITS))
    high = _OVERFLOW_SCALE * _fma(high_scale, rest, high_scale)
    # x < 0: re-biased up; a subnormal result is rounded once, from an extra-precise 1 + y.
    low_scale = _from_bits(scale_bits + (_UNDERFLOW_BIAS << _MANTISSA_BITS))
    scaled_rest = low_scale * rest
    low = low_scale + scaled_rest
    low_error = (low_scale - low) + scaled_rest
    one_plus = 1.0 + low
    one_plus_error = ((1.0 - one_plus) + low) + low_error
    subnormal = (one_plus + one_plus_error) - 1.0
    subnormal = 0.0 if subnormal == 0.0 else subnormal    # +0, never -0
    low = subnormal if low < 1.0 else low
    low = _UNDERFLOW_SCALE * low
    large = high if (n_bits & _SIGN_OF_INTEGER) == 0 else low
    beyond = 0.0 if x < 0.0 else math.inf                 # |x| >= 1024
    beyond = 1.0 + x if top == _TOP_NON_FINITE else beyond
    beyond = 0.0 if x == -math.inf else beyond
    result = large if top < _TOP_HUGE else beyond
    result = ordinary if top < _TOP_LARGE else result
    return 1.0 + x if top < _TOP_TINY else result
