#!/usr/bin/env python3
"""Rebuilds examples/fern3 from the shared fern data (run once; the result is committed).

Three of fern's raw phone photos become the sources (images/), a fourth between them the held-out
target (holdout/images/); all downscaled to 1008 px wide with EXIF kept by `sparsenvs downscale`.
Each folder gets the reference poses_bounds.npy rows of its photos (LLFF release, matched by the
original file name via raw_names.txt), so the example is also a small LLFF scene with known
cameras: `sparsenvs import-llff --factor 1` reads it and pose estimates can be scored against it.

usage: scripts/make_example_fern3.py SPARSENVS_BINARY DATA_DIR
"""
import pathlib
import shutil
import struct
import subprocess
import sys
import tempfile

SOURCES = ["IMG_4026.JPG", "IMG_4030.JPG", "IMG_4034.JPG"]
HOLDOUT = ["IMG_4032.JPG"]


def read_rows(path):
    data = path.read_bytes()
    assert data[:6] == b"\x93NUMPY" and data[6] == 1
    header_len = struct.unpack("<H", data[8:10])[0]
    header = data[10:10 + header_len].decode()
    assert "'<f8'" in header and "False" in header
    payload = data[10 + header_len:]
    n = len(payload) // (17 * 8)
    return [struct.unpack("<17d", payload[i * 136:(i + 1) * 136]) for i in range(n)]


def write_rows(path, rows):
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (%d, 17), }" % len(rows)
    header += " " * ((16 - (10 + len(header) + 1) % 16) % 16) + "\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() +
                     b"".join(struct.pack("<17d", *r) for r in rows))


def main():
    binary, data = sys.argv[1], pathlib.Path(sys.argv[2]) / "llff" / "fern"
    names = (data / "raw_names.txt").read_text().split()
    rows = read_rows(data / "poses_bounds.npy")
    assert len(names) == len(rows)
    out = pathlib.Path(__file__).resolve().parent.parent / "examples" / "fern3"
    for folder, photos in ((out, SOURCES), (out / "holdout", HOLDOUT)):
        with tempfile.TemporaryDirectory() as tmp:
            for p in photos:
                shutil.copy(data / "raw" / p, tmp)
            shutil.rmtree(folder / "images", ignore_errors=True)
            subprocess.run([binary, "downscale", "--images", tmp, "--out", str(folder / "images"),
                            "--max-size", "1008", "--jpeg-quality", "90"], check=True)
        write_rows(folder / "poses_bounds.npy", [rows[names.index(p)] for p in sorted(photos)])


if __name__ == "__main__":
    main()
