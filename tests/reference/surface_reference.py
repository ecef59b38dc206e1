#!/usr/bin/env python3
"""Independent reference values for tests/integration/surfaces.rs, computed with numpy.

Run: python3 tests/reference/surface_reference.py ../shared/data
Reads sample-land.x3p's point data directly (918 x 256 little-endian f64 metres), removes
the least-squares plane through the valid points, and prints the ISO 25178 height parameters.
"""
import sys, zipfile
import numpy as np

z = zipfile.ZipFile(f"{sys.argv[1]}/surface/x3ptools/sample-land.x3p")
d = np.frombuffer(z.read("sample-land/bindata/data.bin"), dtype="<f8").reshape(256, 918) * 1e6
v = np.isfinite(d)
yy, xx = np.mgrid[0:256, 0:918]
A = np.c_[np.ones(v.sum()), xx[v], yy[v]]
c, *_ = np.linalg.lstsq(A, d[v], rcond=None)
r = d[v] - A @ c
sq = np.sqrt((r ** 2).mean())
print("valid", v.sum())
print("Sa", np.abs(r).mean(), "Sq", sq, "Ssk", (r ** 3).mean() / sq ** 3, "Sku", (r ** 4).mean() / sq ** 4,
      "Sp", r.max(), "Sv", -r.min(), "Sz", r.max() - r.min())

# test_uncompressed.sur (Digital Surf, a DVD's surface): the 512-byte header plus a 21-byte
# comment, then 512 x 512 little-endian i32; z = raw * spacing_z (mm) -> µm. Plane removed.
b = open(f"{sys.argv[1]}/surface/surfalize/test_uncompressed.sur", "rb").read()
import struct
sx, sy, sz = struct.unpack("<fff", b[120:132])
d = np.frombuffer(b[533:], dtype="<i4").reshape(512, 512).astype(np.float64) * np.float64(sz) * 1e3
yy, xx = np.mgrid[0:512, 0:512]
A = np.c_[np.ones(d.size), xx.ravel(), yy.ravel()]
c, *_ = np.linalg.lstsq(A, d.ravel(), rcond=None)
r = d.ravel() - A @ c
sq = np.sqrt((r ** 2).mean())
print("SUR pitch_mm", np.float64(sx), np.float64(sy))
print("SUR Sa", np.abs(r).mean(), "Sq", sq, "Ssk", (r ** 3).mean() / sq ** 3, "Sku", (r ** 4).mean() / sq ** 4)
