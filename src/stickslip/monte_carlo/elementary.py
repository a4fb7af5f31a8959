"""Elementary functions for the kernels' critical path, written once for numba and for Python.

:func:`log1p` is plain Python on three primitives, :func:`fma` (a fused multiply-add, rounded
once), :func:`float_bits` and :func:`bits_float` (the IEEE-754 bit pattern of a float64 and
back). In Python they are exact emulations (``fractions.Fraction`` for the fused multiply-add,
``struct`` for the bits); compiled by numba they are LLVM's ``llvm.fma.f64`` (one instruction on
a CPU with FMA) and bit casts. The same source therefore gives the same bits in a kernel and in
:mod:`stickslip.monte_carlo.numpy_replica`, which calls the Python version.
"""

from __future__ import annotations

import math
import struct
from fractions import Fraction

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic, overload


def fma(a: float, b: float, c: float) -> float:
    """a b + c rounded once (exact rational arithmetic, then one correctly rounded division)."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


def float_bits(x: float) -> int:
    """The bit pattern of the float64 x as a signed 64-bit integer."""
    return struct.unpack("<q", struct.pack("<d", x))[0]


def bits_float(i: int) -> float:
    """The float64 whose bit pattern is the signed 64-bit integer i."""
    return struct.unpack("<d", struct.pack("<q", i))[0]


@intrinsic
def _fma_intrinsic(typingctx, a, b, c):
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@intrinsic
def _float_bits_intrinsic(typingctx, x):
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _bits_float_intrinsic(typingctx, i):
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@overload(fma, inline="always")
def _fma_overload(a, b, c):
    return lambda a, b, c: _fma_intrinsic(float(a), float(b), float(c))


@overload(float_bits, inline="always")
def _float_bits_overload(x):
    return lambda x: _float_bits_intrinsic(float(x))


@overload(bits_float, inline="always")
def _bits_float_overload(i):
    return lambda i: _bits_float_intrinsic(np.int64(i))


# log1p: u = 1 + z = 2^k m, m in [1, 2), c_i = 1 + i/128 the table point nearest m (i = 0..128);
# log(u) = k ln2 + ln c_i + log1p(r), r = m / c_i - 1 = fma(m, 1/c_i, -1), |r| <= 2^-8
_LOG_CELLS = 128
_MANTISSA = (1 << 52) - 1
_ONE_BITS = 0x3FF0000000000000
#: ln 2 split so that k LN2_HI is exact for |k| < 2^11 (fdlibm's constants)
LN2_HI = 6.93147180369123816490e-01
LN2_LO = 1.90821492927058770002e-10


def _log_tables():
    """1/c_i rounded, and ln c_i as -ln of that rounded value (so r's reference is exact):
    c_0 = 1 gives exactly 1 and 0, so that small z lose nothing."""
    inv = np.array([1.0 / (1.0 + i / _LOG_CELLS) for i in range(_LOG_CELLS + 1)])
    return inv, np.array([-math.log(x) for x in inv])


LOG_INV_C, LOG_C = _log_tables()
# Taylor coefficients of log1p(r) - r, r^2 .. r^7 (truncation r^8/8 < 2^-59 |r|)
_A2, _A3, _A4, _A5, _A6, _A7 = -1.0 / 2.0, 1.0 / 3.0, -1.0 / 4.0, 1.0 / 5.0, -1.0 / 6.0, 1.0 / 7.0


def log1p(z: float) -> float:
    """ln(1 + z) for z >= 0 (dimensionless), within 3 ulp of numpy's (tests/monte_carlo/test_elementary.py).

    A table of 129 points and a degree-7 polynomial, its terms combined in Estrin's form with
    fused multiply-adds, for a shorter latency on the kernel's critical path than libm's
    ``log1p``. The rounding error c of 1 + z is added back as c / (1 + z).
    """
    u = 1.0 + z
    c = z - (u - 1.0)  # exact: the rounding error of 1 + z
    b = float_bits(u)
    k = (b >> 52) - 1023  # u = 2^k m, m in [1, 2)
    mb = b & _MANTISSA
    i = (mb + (1 << 44)) >> 45  # the nearest of the 129 points 1 + i/128
    m = bits_float(mb | _ONE_BITS)
    inv = LOG_INV_C[i]
    r = fma(m, inv, -1.0)
    kf = float(k)
    hi = (kf * LN2_HI + LOG_C[i]) + r
    lo = kf * LN2_LO + c * (inv * bits_float((1023 - k) << 52))  # c / u ~ c 2^-k / c_i
    r2 = r * r
    s = fma(r2, fma(r2, fma(_A7, r, _A6), fma(_A5, r, _A4)), fma(_A3, r, _A2))
    return hi + fma(r2, s, lo)


log1p_compiled = nb.njit(inline="always")(log1p)
