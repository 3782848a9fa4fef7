"""Compiled element-wise kernels of the fast engine's hot paths (numba, CPU).

Each kernel fuses a few array operations into one pass over memory, where NumPy would make
temporaries: the pyramids' row and column passes (the separable 4-sided one's and, position by
position, the 3-sided one's), their factors, transforms and
modulation sum (and its first-order change, for the Jacobian calibration) a block of lines at a
time in the core's cache, the FFTs ducc0's own called from compiled code through rocket-fft; and
the reconstructor's product from a half-precision matrix with single-precision accumulation.

numba and rocket-fft are imported here only, when the fast engine is first built: ``psidesign``
and the rest of ``psisim`` never pay for it. numba's parallel loops run on its ``workqueue``
layer: its default OpenMP layer spin-waits between loops and then fights ducc0's FFT threads for
the two cores (measured 3.5x slower; issue 14). The setting is made before the first parallel
kernel is compiled.
"""

from __future__ import annotations

import numba
import numpy as np
import rocket_fft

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


@numba.njit(fastmath=True, nogil=True, cache=True)
def _transformed_rows(source, factors, per_row, first, count, columns, target):  # pragma: no cover
    """target[j, first + i] = FFT_x(source[first + i, :] * factor)[columns[j]] for i < count:
    the rows' products with their factor (``factors[first + i]`` when ``per_row``, else
    ``factors[0]``), their transforms (ducc0's, through rocket-fft, one thread) and the kept
    columns written out transposed, all in the core's cache."""
    size = source.shape[1]
    lines = np.empty((count, size), np.complex64)
    for i in range(count):
        line, factor = source[first + i], factors[first + i if per_row else 0]
        for x in range(size):
            lines[i, x] = line[x] * factor[x]
    rocket_fft.c2c(lines, lines, np.array([1]), True, 1.0, 1)
    for j in range(columns.size):
        column, row = columns[j], target[j]
        for i in range(count):
            row[first + i] = lines[i, column]


@_kernel
def masked_row_pass(focal, mask, columns, block, out):  # pragma: no cover - compiled
    """out[b, j, y] = FFT_x(focal[b, y, :] * mask[y, :])[columns[j]]: the row transforms of one
    modulation position of a pyramid whose mask is not an outer product (the 3-sided one), on
    the kept detector columns only, stored transposed (column, then y) for `column_pass` (with
    one group and a unit column factor). Tasks of ``block`` rows as in `row_pass`."""
    batch, size = focal.shape[0], focal.shape[1]
    blocks = (size + block - 1) // block
    for task in numba.prange(batch * blocks):
        b = task // blocks
        first = (task % blocks) * block
        _transformed_rows(focal[b], mask, True, first, min(block, size - first), columns, out[b])


#: What `column_pass` does with each modulation position's detector field E_k on the kept rows.
POWER, LINEAR, KEEP = 0, 1, 2


@_kernel
def row_pass(focal, factors, columns, block, out):  # pragma: no cover - compiled
    """out[b, g, j, y] = FFT_x(focal[b, y, :] * factors[g, :])[columns[j]]: the separable
    pyramid's row transforms, one per distinct row factor g, on the kept detector columns only,
    stored transposed (column, then y) for the column pass.

    Each task takes ``block`` rows of one field and one factor (`_transformed_rows`): their
    products, transforms and the kept columns written out stay in the core's cache, so the
    products and the transposition cost no pass over memory of their own.
    """
    batch, size = focal.shape[0], focal.shape[1]
    groups = factors.shape[0]
    blocks = (size + block - 1) // block
    for task in numba.prange(batch * groups * blocks):
        b = task // (groups * blocks)
        g = (task // blocks) % groups
        first = (task % blocks) * block
        count = min(block, size - first)
        _transformed_rows(focal[b], factors[g : g + 1], False, first, count, columns, out[b, g])


@_kernel
def column_pass(  # pragma: no cover - compiled
    rows, groups, factors, starts, length, block, mode, reference, power
):
    """The separable pyramid's column transforms and modulation sum, on the kept rows.

    For each modulation position k: E_k[b, j, :] = FFT_y(rows[b, groups[k], j, :] * factors[k])
    (``rows`` from `row_pass`), read on the kept rows, the bands [starts[n], starts[n] + length)
    in turn (index i). ``mode`` POWER: power[b, j, i] += |E_k|^2 summed over k (the frame);
    LINEAR: power[b, j, i] += 2 Re(conj(reference[k, j, i]) E_k) (the first-order change of
    |E0 + dE|^2 for a field change dE around the field of the reference); KEEP (one field):
    reference[k, j, i] = E_k (``reference`` is read in LINEAR and written in KEEP only). Each
    task takes ``block`` columns through all positions, so the products, the transforms and the
    sums stay in the core's cache.
    """
    batch, kept, size = rows.shape[0], rows.shape[2], rows.shape[3]
    positions = groups.size
    blocks = (kept + block - 1) // block
    axes = np.array([1])
    for task in numba.prange(batch * blocks):
        b = task // blocks
        first = (task % blocks) * block
        count = min(block, kept - first)
        lines = np.empty((count, size), np.complex64)
        for k in range(positions):
            source, factor = rows[b, groups[k]], factors[k]
            for j in range(count):
                row = source[first + j]
                for y in range(size):
                    lines[j, y] = row[y] * factor[y]
            rocket_fft.c2c(lines, lines, axes, True, 1.0, 1)
            for j in range(count):
                line, target = lines[j], power[b, first + j]
                for band in range(starts.size):
                    offset, origin = band * length, starts[band]
                    if mode == POWER:
                        for i in range(length):
                            value = line[origin + i]
                            target[offset + i] += value.real**2 + value.imag**2
                    elif mode == LINEAR:
                        base = reference[k, first + j]
                        for i in range(length):
                            value, zero = line[origin + i], base[offset + i]
                            target[offset + i] += 2 * (
                                zero.real * value.real + zero.imag * value.imag
                            )
                    else:
                        reference[k, first + j, offset : offset + length] = line[
                            origin : origin + length
                        ]


@_kernel
def half_matvec(matrix, row_scale, vector, out):  # pragma: no cover - compiled
    """out = row_scale * (matrix @ vector) for ``matrix`` the bits of IEEE float16 values (int16).

    Each half is widened to float32 exactly by moving its exponent and mantissa bits into a
    float32's (shift by 13) and keeping its sign (bit 31 once the int16 is sign-extended). That
    float32 is the half's value times 2^-112 (the exponent biases are 15 and 127), so ``vector``
    must come already multiplied by 2^112 (`psisim.control.reconstructor.HalfPrecisionReconstructor`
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
