"""The plant's exp (ehas_plant.exponential): accurate, equal in SIMD and scalar code, and equal
to the libm exp it replaced where that is glibc's FMA variant."""
import math
import platform
from decimal import Decimal, Overflow, localcontext
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from ehas_plant.exponential import exp

# Ranges of x: the Stribeck curve's (-(v/v_s)^2 down to a few hundred), around 0, the whole
# finite range, the subnormal results, and the overflow edge with the re-biased scales.
RANGES = [(-50.0, 0.0), (-1.0, 1.0), (-1e-3, 1e-3), (-745.2, 709.79), (-745.2, -708.0),
          (-1100.0, -500.0), (500.0, 720.0)]
SPECIAL = [0.0, -0.0, math.inf, -math.inf, 709.782712893384, 709.7827128933841, 710.0,
           -745.1332191019411, -745.1332191019412, -746.0, 1e-300, -1e-300, 5e-324, 1e308,
           -1e308, 2.0 ** -54, -2.0 ** -54, 2.0 ** -55, 512.0, -512.0, 1024.0, -1024.0,
           -708.3964185322641, -708.3964185322642]


@njit
def _exp_loop(x, out):
    # A plain loop over an array: LLVM vectorises it (four lanes per AVX2 instruction).
    for i in range(x.shape[0]):
        out[i] = exp(x[i])


@njit
def _exp_one(x):
    return exp(x)


def _points(size=40_000, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(lo, hi, size) for lo, hi in RANGES] + [SPECIAL])


def _vector_exp(x):
    out = np.empty_like(x)
    _exp_loop(x, out)
    return out


def _libm_exp(value):
    try:
        return math.exp(value)
    except OverflowError:
        return math.inf


def test_error_is_below_0_51_ulp():
    x = _points(size=300)
    y = _vector_exp(x)
    with localcontext() as context:
        context.prec = 40
        context.traps[Overflow] = False     # exp(1e308): Infinity
        for value, result in zip(x, y):
            exact = Decimal(float(value)).exp()
            nearest = float(exact)
            if math.isinf(nearest) or nearest == 0.0:
                assert result == nearest, value
                continue
            # The ulp of the double nearest to the exact value (subnormal: 2^-1074).
            ulp = Decimal(math.ulp(nearest))
            assert abs(Decimal(float(result)) - exact) < Decimal('0.51') * ulp, value


def test_special_values():
    assert _exp_one(0.0) == 1.0 and _exp_one(-0.0) == 1.0
    assert _exp_one(math.inf) == math.inf and _exp_one(-math.inf) == 0.0
    assert math.isnan(_exp_one(math.nan))
    assert _exp_one(-746.0) == 0.0 and math.copysign(1.0, _exp_one(-746.0)) == 1.0
    assert _exp_one(-745.1332191019411) == 5e-324
    assert _exp_one(709.782712893384) == 1.7976931348622732e308
    assert _exp_one(709.7827128933841) == math.inf


def test_vectorised_loop_equals_scalar_calls_bit_for_bit():
    # The lanes of ehas_plant.lanes and the scalar model must compute the same exp.
    x = _points(size=2_000, seed=1)
    scalar = np.array([_exp_one(value) for value in x])
    np.testing.assert_array_equal(_vector_exp(x).view(np.int64), scalar.view(np.int64))


def _glibc_fma_exp():
    """True where math.exp is glibc's exp (>= 2.28) in its x86-64 FMA variant."""
    library, version = platform.libc_ver()
    cpuinfo = Path('/proc/cpuinfo')
    if library != 'glibc' or platform.machine() != 'x86_64' or not cpuinfo.exists():
        return False
    flags = cpuinfo.read_text()
    return (tuple(int(part) for part in version.split('.')[:2]) >= (2, 28)
            and ' fma' in flags and ' avx2' in flags)


@pytest.mark.skipif(not _glibc_fma_exp(), reason='math.exp is not glibc\'s x86-64 FMA exp')
def test_equals_glibc_exp_bit_for_bit():
    # What makes the model's results those of the np.exp it computed before.
    x = _points()
    reference = np.array([_libm_exp(value) for value in x])
    np.testing.assert_array_equal(_vector_exp(x).view(np.int64), reference.view(np.int64))
