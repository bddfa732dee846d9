"""Images: to 8-bit, PNG in and out, and comparison with a reference.

The PNG writer and reader are small and written here (zlib only), so that saving a preview
costs a few milliseconds and reading a reference image needs no image library. The reader
handles what the project writes and what common tools write for 8-bit images: greyscale,
RGB, palette, grey+alpha and RGBA, non-interlaced, with all five row filters.
"""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}   # PNG colour type -> samples per pixel


def to_uint8(image: NDArray) -> NDArray[np.uint8]:
    """Float image in [0, 1] to uint8 as a canvas does: clamp, then round half to even.

    This is what the article's ``Math.min(col * 255, 255)`` stored into a
    ``Uint8ClampedArray`` gives (the typed array clamps to [0, 255] and rounds half to even).
    NaN becomes 0, as in the typed array. uint8 input is returned unchanged.
    """
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a
    if a.dtype.kind not in "fiub":
        raise TypeError(f"image: expected numbers, got dtype {a.dtype}")
    scaled = np.clip(np.asarray(a, dtype=np.float64) * 255.0, 0.0, 255.0)
    return np.rint(np.nan_to_num(scaled, nan=0.0)).astype(np.uint8)


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def _as_rgb8(image: NDArray) -> NDArray[np.uint8]:
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"image: expected shape (H, W), (H, W, 3) or (H, W, 4), got {np.shape(image)}")
    return np.ascontiguousarray(to_uint8(a))


def encode_png(image: NDArray, level: int = 1) -> bytes:
    """PNG file bytes of an (H, W, 3) uint8 image (or float, via :func:`to_uint8`); fast
    enough for live previews (low zlib level). (H, W) and (H, W, 4) give grey and RGBA."""
    a = _as_rgb8(image)
    h, w, c = a.shape
    colour_type = {1: 0, 3: 2, 4: 6}[c]
    raw = np.empty((h, 1 + w * c), np.uint8)
    raw[:, 0] = 0                                  # filter type 0 (None) on every row
    raw[:, 1:] = a.reshape(h, w * c)
    header = struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0)
    return (PNG_SIGNATURE + _chunk(b"IHDR", header)
            + _chunk(b"IDAT", zlib.compress(raw.tobytes(), level)) + _chunk(b"IEND", b""))


def save_png(path: str | os.PathLike, image: NDArray) -> None:
    """Write an (H, W, 3) uint8 image (or float, via :func:`to_uint8`) as PNG."""
    Path(path).write_bytes(encode_png(image, level=6))


def _unfilter(data: bytes, h: int, w: int, bpp: int) -> NDArray[np.uint8]:
    """Undo the per-row PNG filters; vectorised over a row except for Average and Paeth,
    whose left neighbour dependence is resolved pixel by pixel (bpp bytes at a time)."""
    stride = w * bpp
    rows = np.frombuffer(data, np.uint8)
    if rows.size < h * (stride + 1):
        raise ValueError("PNG: image data is truncated")
    rows = rows[:h * (stride + 1)].reshape(h, stride + 1)
    out = np.zeros((h + 1, stride + bpp), np.int32)        # row -1 and left padding are zero
    for y in range(h):
        ftype, line = rows[y, 0], rows[y, 1:].astype(np.int32)
        up = out[y, bpp:]
        cur = out[y + 1]
        if ftype == 0:
            cur[bpp:] = line
        elif ftype == 2:
            cur[bpp:] = (line + up) & 0xFF
        elif ftype == 1:
            # Sub: a running sum along each of the bpp byte lanes.
            lanes = line.reshape(w, bpp)
            cur[bpp:] = (np.cumsum(lanes, axis=0) & 0xFF).reshape(-1)
        elif ftype in (3, 4):
            upleft = out[y, :stride]
            for x in range(0, stride, bpp):
                a = cur[x:x + bpp]
                b = up[x:x + bpp]
                if ftype == 3:
                    cur[bpp + x:bpp + x + bpp] = (line[x:x + bpp] + ((a + b) >> 1)) & 0xFF
                else:
                    c = upleft[x:x + bpp]
                    p = a + b - c
                    pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
                    pred = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
                    cur[bpp + x:bpp + x + bpp] = (line[x:x + bpp] + pred) & 0xFF
        else:
            raise ValueError(f"PNG: unknown filter type {int(ftype)} in row {y}")
    return out[1:, bpp:].astype(np.uint8)


def decode_png(data: bytes, source: str = "<png>") -> NDArray[np.uint8]:
    """Decode 8-bit non-interlaced PNG bytes to (H, W, 3) uint8 (alpha dropped, grey and
    palette expanded to RGB). ``ValueError`` naming ``source`` for anything else."""
    if data[:8] != PNG_SIGNATURE:
        raise ValueError(f"{source}: not a PNG file")
    pos, idat, palette, header = 8, [], None, None
    while pos + 8 <= len(data):
        length, tag = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length:
            raise ValueError(f"{source}: truncated {tag.decode('latin-1')} chunk")
        if tag == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif tag == b"PLTE":
            palette = np.frombuffer(body, np.uint8).reshape(-1, 3)
        elif tag == b"IDAT":
            idat.append(body)
        elif tag == b"IEND":
            break
        pos += 12 + length
    if header is None or not idat:
        raise ValueError(f"{source}: missing IHDR or IDAT chunk")
    w, h, depth, ctype, _, _, interlace = header
    if depth != 8 or ctype not in _CHANNELS or interlace != 0:
        raise ValueError(f"{source}: only 8-bit non-interlaced PNG is supported "
                         f"(bit depth {depth}, colour type {ctype}, interlace {interlace})")
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as exc:
        raise ValueError(f"{source}: corrupt image data ({exc})") from None
    try:
        px = _unfilter(raw, h, w, _CHANNELS[ctype]).reshape(h, w, _CHANNELS[ctype])
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    if ctype == 3:
        if palette is None:
            raise ValueError(f"{source}: palette image without PLTE chunk")
        return palette[px[:, :, 0]]
    if ctype in (0, 4):
        return np.repeat(px[:, :, :1], 3, axis=2)
    return np.ascontiguousarray(px[:, :, :3])


def load_png(path: str | os.PathLike) -> NDArray[np.uint8]:
    """Read a PNG as (H, W, 3) uint8."""
    return decode_png(Path(path).read_bytes(), str(path))


def compare_images(got: NDArray, expected: NDArray, tolerance: int = 1) -> dict:
    """Per-pixel comparison of two uint8 images: ``{"fraction_ok", "max_diff", "mean_abs",
    "psnr", "diff"}`` where a pixel is ok if every channel is within ``tolerance`` and
    ``diff`` is a uint8 image of the same shape that shows where they differ. Float images
    are converted with :func:`to_uint8` first."""
    a, b = to_uint8(got), to_uint8(expected)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: got {a.shape}, expected {b.shape}")
    d = np.abs(a.astype(np.int16) - b.astype(np.int16))
    per_pixel = d.max(axis=-1) if d.ndim == 3 else d
    mse = float(np.mean(d.astype(np.float64) ** 2))
    # Exaggerate small differences so that a 1-level error is visible: 0 -> black, >= 8 -> white.
    diff = np.clip(d * 32, 0, 255).astype(np.uint8)
    return {
        "fraction_ok": float(np.mean(per_pixel <= tolerance)),
        "max_diff": int(d.max()) if d.size else 0,
        "mean_abs": float(d.mean()) if d.size else 0.0,
        "psnr": float("inf") if mse == 0 else float(10 * np.log10(255.0 ** 2 / mse)),
        "diff": diff,
    }
