"""solutions.image: 8-bit conversion as a canvas does it, the PNG writer and reader, comparison.

Ground truth comes from outside the code under test: Python's own ``round`` (half to even,
as ECMAScript's ToUint8Clamp), the PNG byte layout of the specification, PNG filters written
out here by hand, and Pillow (matplotlib's image reader and writer).
"""
import io
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from solutions.image import compare_images, decode_png, encode_png, load_png, save_png, to_uint8


# --- to_uint8 -------------------------------------------------------------------------------

def _exact_half(k):
    """A double x with x * 255 == k + 0.5 exactly (so the test really exercises the tie)."""
    x = (k + 0.5) / 255
    for cand in (x, np.nextafter(x, 1), np.nextafter(x, 0)):
        if float(cand) * 255 == k + 0.5:
            return float(cand)
    pytest.skip(f"no double with x*255 == {k}.5")


def test_to_uint8_clamps_and_rounds_half_to_even():
    vals = [0.0, 1.0, -0.3, 1.7, 0.5, 0.25, 0.2, _exact_half(126), _exact_half(127), _exact_half(0)]
    got = to_uint8(np.array(vals))
    # ToUint8Clamp: clamp to [0, 255], then round half to even (Python's round does that)
    want = [round(min(max(v * 255, 0), 255)) for v in vals]
    assert got.dtype == np.uint8
    assert got.tolist() == want
    assert want[4] == 128 and want[7] == 126 and want[8] == 128 and want[9] == 0   # the ties


def test_to_uint8_nan_is_zero_and_uint8_passes_through():
    assert to_uint8(np.array([np.nan, np.inf, -np.inf])).tolist() == [0, 255, 0]
    a = np.arange(256, dtype=np.uint8)
    assert to_uint8(a) is a


# --- PNG writer -----------------------------------------------------------------------------

def _chunks(data):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, out = 8, []
    while pos < len(data):
        n, tag = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        crc, = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        assert crc == zlib.crc32(tag + body) & 0xFFFFFFFF, tag
        out.append((tag, body))
        pos += 12 + n
    return out


def test_encode_png_byte_layout():
    img = np.array([[[255, 0, 10], [1, 2, 3]]], dtype=np.uint8)       # 1 row, 2 pixels
    chunks = _chunks(encode_png(img))
    assert [t for t, _ in chunks] == [b"IHDR", b"IDAT", b"IEND"]
    assert struct.unpack(">IIBBBBB", chunks[0][1]) == (2, 1, 8, 2, 0, 0, 0)
    assert zlib.decompress(chunks[1][1]) == bytes([0, 255, 0, 10, 1, 2, 3])
    assert chunks[2][1] == b""


def test_png_round_trip_against_pillow(tmp_path):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    path = tmp_path / "x.png"
    save_png(str(path), img)
    assert np.array_equal(np.asarray(Image.open(path).convert("RGB")), img)
    assert np.array_equal(load_png(str(path)), img)
    # float input goes through to_uint8
    f = rng.random((4, 5, 3)) * 1.2
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(encode_png(f)))), to_uint8(f))


# --- PNG reader -----------------------------------------------------------------------------

def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def _filter_rows(img, ftypes):
    """Forward PNG filters, byte by byte as the specification writes them."""
    h, w, c = img.shape
    rows = img.reshape(h, w * c).astype(int)
    out = bytearray()
    for y in range(h):
        f = ftypes[y % len(ftypes)]
        out.append(f)
        for x in range(w * c):
            a = rows[y, x - c] if x >= c else 0
            b = rows[y - 1, x] if y > 0 else 0
            cc = rows[y - 1, x - c] if (x >= c and y > 0) else 0
            pred = [0, a, b, (a + b) // 2, _paeth(a, b, cc)][f]
            out.append((rows[y, x] - pred) % 256)
    return bytes(out)


def _png(img, ftypes, colour_type):
    h, w, _ = img.shape
    def chunk(tag, body):
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(_filter_rows(img, ftypes))) + chunk(b"IEND", b""))


@pytest.mark.parametrize("ftype", [0, 1, 2, 3, 4, "mixed"])
@pytest.mark.parametrize("channels", [3, 4])
def test_load_png_all_filter_types(ftype, channels):
    rng = np.random.default_rng(7)
    # smooth plus noise, so predictions are sometimes right and sometimes wrap around
    y, x = np.mgrid[0:9, 0:11]
    img = ((x[..., None] * 23 + y[..., None] * 17 + np.arange(channels) * 60
            + rng.integers(0, 40, (9, 11, channels))) % 256).astype(np.uint8)
    ftypes = [0, 1, 2, 3, 4] if ftype == "mixed" else [ftype]
    got = decode_png(_png(img, ftypes, 2 if channels == 3 else 6))
    assert np.array_equal(got, img[:, :, :3])


@pytest.mark.parametrize("mode", ["RGB", "RGBA", "L", "P", "LA"])
def test_load_png_reads_pillow_files(tmp_path, mode):
    rng = np.random.default_rng(3)
    y, x = np.mgrid[0:40, 0:30]
    base = np.stack([x * 8, y * 6, (x + y) * 3], -1).astype(np.uint8) + rng.integers(0, 8, (40, 30, 3)).astype(np.uint8)
    im = Image.fromarray(base).convert(mode)
    path = tmp_path / f"{mode}.png"
    im.save(path, optimize=True)          # Pillow picks its own (adaptive) filters
    want = np.asarray(Image.open(path).convert("RGB"))
    assert np.array_equal(load_png(str(path)), want)


def test_load_png_reference_image_matches_pillow():
    ref = "assets/reference/article_400x300.png"
    assert np.array_equal(load_png(ref), np.asarray(Image.open(ref).convert("RGB")))


def test_load_png_errors_name_the_file(tmp_path):
    bad = tmp_path / "not.png"
    bad.write_bytes(b"hello")
    with pytest.raises(ValueError, match="not.png: not a PNG"):
        load_png(str(bad))
    img = np.zeros((2, 2, 3), np.uint8)
    data = bytearray(encode_png(img))
    data[24] = 16                                     # bit depth in IHDR
    p16 = tmp_path / "deep.png"
    p16.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="deep.png: only 8-bit non-interlaced"):
        load_png(str(p16))


# --- comparison -----------------------------------------------------------------------------

def test_compare_images():
    a = np.zeros((10, 10, 3), np.uint8)
    b = a.copy()
    b[0, 0, 1] = 1            # within tolerance 1
    b[5, 5, 2] = 9            # outside
    c = compare_images(a, b)
    assert c["fraction_ok"] == 0.99
    assert c["max_diff"] == 9
    assert c["mean_abs"] == pytest.approx(10 / 300)
    assert c["diff"].shape == (10, 10, 3) and c["diff"][5, 5, 2] == 255 and c["diff"][0, 1].max() == 0
    assert compare_images(a, a)["psnr"] == float("inf")
    with pytest.raises(ValueError, match="shape"):
        compare_images(a, a[:5])
