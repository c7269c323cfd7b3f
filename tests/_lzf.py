"""A small LZF compressor for tests: PCD ``binary_compressed`` files with back references."""

from __future__ import annotations


def lzf_compress(data: bytes) -> bytes:
    """Greedy LZF: back references to the last place each 3-byte string was seen, else literals."""
    out, literals, seen = bytearray(), bytearray(), {}
    i = 0

    def flush() -> None:
        for start in range(0, len(literals), 32):
            chunk = literals[start:start + 32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
        literals.clear()

    while i < len(data):
        key = data[i:i + 3]
        ref = seen.get(key) if len(key) == 3 else None
        seen[key] = i
        if ref is not None and i - ref - 1 < 8192:
            length = 3
            while i + length < len(data) and length < 264 and data[ref + length] == data[i + length]:
                length += 1
            flush()
            distance, n = i - ref - 1, length - 2
            if n < 7:
                out.append((n << 5) | (distance >> 8))
            else:
                out.append((7 << 5) | (distance >> 8))
                out.append(n - 7)
            out.append(distance & 255)
            i += length
        else:
            literals.append(data[i])
            i += 1
    flush()
    return bytes(out)


def compressed_pcd(fields: dict, sizes: dict, types: dict) -> bytes:
    """A PCD file with DATA binary_compressed from ``{name: array}`` (one value per point)."""
    import numpy as np

    names = list(fields)
    n = len(next(iter(fields.values())))
    header = "\n".join([
        "VERSION 0.7", "FIELDS " + " ".join(names), "SIZE " + " ".join(str(sizes[k]) for k in names),
        "TYPE " + " ".join(types[k] for k in names), "COUNT " + " ".join("1" for _ in names),
        f"WIDTH {n}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", "DATA binary_compressed",
    ]) + "\n"
    letters = {"F": "f", "U": "u", "I": "i"}
    body = b"".join(np.asarray(fields[k], dtype=f"<{letters[types[k]]}{sizes[k]}").tobytes() for k in names)
    packed = lzf_compress(body)
    return header.encode() + np.array([len(packed), len(body)], "<u4").tobytes() + packed
