"""Compiled element-wise kernels of the fast engine's hot paths (numba, CPU).

Each kernel fuses a few array operations into one pass over memory, where NumPy would make
temporaries: the column factors of the separable pyramid, the modulation sum of its intensities
(and of their first-order change, for the Jacobian calibration), and the reconstructor's product
from a half-precision matrix with single-precision accumulation.

numba is imported here only, when the fast engine is first built: ``psidesign`` and the rest of
``psisim`` never pay for it. numba's parallel loops run on its ``workqueue`` layer: its default
OpenMP layer spin-waits between loops and then fights ducc0's FFT threads for the two cores
(measured 3.5x slower; issue 14). The setting is made before the first parallel kernel is compiled.
"""

from __future__ import annotations

import numba
import numpy as np

numba.config.THREADING_LAYER = "workqueue"

#: Elements below which a kernel runs on one thread: a parallel launch of the workqueue layer
#: costs about 0.2 ms (measured), more than a small kernel's whole work (Keck II's).
PARALLEL_ELEMENTS = 1 << 20


def _kernel(function):
    """``function`` compiled twice, parallel (cached on disk) and serial, and called as the
    one that suits the largest array it is given (`PARALLEL_ELEMENTS`)."""
    options = {"fastmath": True, "nogil": True}
    parallel = numba.njit(parallel=True, cache=True, **options)(function)
    serial = numba.njit(**options)(function)  # not cached: numba's cache would mix the two

    def run(*arguments):
        largest = max(a.size for a in arguments if isinstance(a, np.ndarray))
        return (parallel if largest >= PARALLEL_ELEMENTS else serial)(*arguments)

    run.__doc__, run.__name__ = function.__doc__, function.__name__
    return run


@_kernel
def multiply_rows(field, factors, out):  # pragma: no cover - compiled
    """out[b, g, y, x] = field[b, y, x] * factors[g, x]: the row pass's inputs."""
    batch, groups, size = out.shape[:3]
    for task in numba.prange(batch * groups * size):
        b = task // (groups * size)
        g = (task // size) % groups
        y = task % size
        source, factor, target = field[b, y], factors[g], out[b, g, y]
        for x in range(source.size):
            target[x] = source[x] * factor[x]


@_kernel
def gather_columns(rows, groups, starts, length, factors, out):  # pragma: no cover - compiled
    """out[b, k, j, y] = rows[b, groups[k], column j, y] * factors[k, y], the columns kept being
    the bands [starts[i], starts[i] + length) in turn.

    The column pass's inputs of the separable pyramid: for each modulation position k the row
    transforms of its row factor (``groups[k]``, stored transposed: column, then y) on the kept
    columns, times its column factor.
    """
    batch, positions, count, size = out.shape
    for task in numba.prange(batch * positions * count):
        b = task // (positions * count)
        k = (task // count) % positions
        j = task % count
        source = rows[b, groups[k], starts[j // length] + j % length]
        factor, target = factors[k], out[b, k, j]
        for y in range(size):
            target[y] = source[y] * factor[y]


@_kernel
def add_power(fields, starts, length, power):  # pragma: no cover - compiled
    """power[b, j, i] += sum over k of |fields[b, k, j, row i]|^2, the rows kept being the bands
    [starts[n], starts[n] + length) in turn: the modulation sum, transposed as the column
    transforms are."""
    batch, positions, count = fields.shape[:3]
    for task in numba.prange(batch * count):
        b = task // count
        j = task % count
        target = power[b, j]
        for k in range(positions):
            source = fields[b, k, j]
            for band in range(starts.size):
                offset, first = band * length, starts[band]
                for i in range(length):
                    value = source[first + i]
                    target[offset + i] += value.real * value.real + value.imag * value.imag


@_kernel
def add_linear_power(fields, reference, starts, length, power):  # pragma: no cover - compiled
    """power[b, j, i] += sum over k of 2 Re(conj(reference[k, j, i]) fields[b, k, j, row i]),
    rows as in `add_power`.

    The first-order change of the modulation sum |E0 + dE|^2 for a change dE of the field
    (``fields``), around the field E0 (``reference``, already on the kept rows).
    """
    batch, positions, count = fields.shape[:3]
    for task in numba.prange(batch * count):
        b = task // count
        j = task % count
        target = power[b, j]
        for k in range(positions):
            source, base = fields[b, k, j], reference[k, j]
            for band in range(starts.size):
                offset, first = band * length, starts[band]
                for i in range(length):
                    value, origin = source[first + i], base[offset + i]
                    target[offset + i] += 2 * (origin.real * value.real + origin.imag * value.imag)


@_kernel
def half_matvec(matrix, row_scale, vector, out):  # pragma: no cover - compiled
    """out = row_scale * (matrix @ vector) for ``matrix`` the bits of IEEE float16 values (int16).

    Each half is widened to float32 exactly by moving its exponent and mantissa bits into a
    float32's (shift by 13) and keeping its sign (bit 31 once the int16 is sign-extended). That
    float32 is the half's value times 2^-112 (the exponent biases are 15 and 127), so ``vector``
    must come already multiplied by 2^112 (`psisim.reconstructor.HalfPrecisionReconstructor`
    does). Sums are float32, as in the float32 product this replaces.
    """
    rows, columns = matrix.shape
    sign = np.int32(-(2**31))
    for i in numba.prange(rows):
        line = matrix[i]
        total = np.float32(0)
        for j in range(columns):
            bits = np.int32(line[j])
            widened = np.int32(((bits & 0x7FFF) << 13) | (bits & sign))
            total += widened.view(np.float32) * vector[j]
        out[i] = total * row_scale[i]


@_kernel
def stream(words, chunks):  # pragma: no cover - compiled
    """Read every word of a 1-D uint64 array once (the bitwise OR of each of ``chunks`` parts):
    the memory floor of a product with the matrix those words hold."""
    size = words.size // chunks
    out = np.zeros(chunks, np.uint64)
    for chunk in numba.prange(chunks):
        total = np.uint64(0)
        for j in range(chunk * size, (chunk + 1) * size):
            total |= words[j]
        out[chunk] = total
    return out
