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
