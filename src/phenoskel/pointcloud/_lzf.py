"""LZF decompression (liblzf's format), the codec of PCL's ``DATA binary_compressed``.

A compiled loop (numba, cached like the renderer's kernels): PCL clouds hold millions of
points. Open3D reads such files too, but keeps only coordinates, colours and normals, not the
per-point class or instance fields phenoskel needs.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def lzf_decompress(src: np.ndarray, size: int) -> tuple[np.ndarray, int]:
    """Unpack ``src`` (uint8) into at most ``size`` bytes.

    Returns the output and the number of bytes written, or ``-(i + 1)`` where input byte
    ``i`` breaks the format (a run past either end, a reference before the start).
    """
    out = np.empty(size, np.uint8)
    i = o = 0
    n = src.size
    while i < n:
        ctrl = np.int64(src[i])
        i += 1
        if ctrl < 32:  # a run of ctrl + 1 literal bytes
            run = ctrl + 1
            if i + run > n or o + run > size:
                return out, -(i + 1)
            out[o:o + run] = src[i:i + run]
            i += run
            o += run
        else:  # a back reference: length (ctrl >> 5) + 2, distance from ctrl & 31 and the next byte
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    return out, -(i + 1)
                length += np.int64(src[i])
                i += 1
            if i >= n:
                return out, -(i + 1)
            ref = o - ((ctrl & 31) << 8) - np.int64(src[i]) - 1
            i += 1
            length += 2
            if ref < 0 or o + length > size:
                return out, -(i + 1)
            for k in range(length):  # byte by byte: the source may overlap the output
                out[o + k] = out[ref + k]
            o += length
    return out, o
