"""Reads a sunline campaign store with Python's own sqlite3 and numpy, its CSV export with the
csv module and its FITS export with astropy: the independent check that a lab's Python can use
what `sunline campaign` writes. Usage: python3 ci/check_campaign.py STORE CSV FITSDIR"""
import csv
import sqlite3
import sys
from pathlib import Path

import numpy as np
from astropy.io import fits

db, csv_path, fits_dir = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
con = sqlite3.connect(db)
meta = dict(con.execute("SELECT key, value FROM meta"))
assert meta["schema_version"] == "1", meta["schema_version"]
assert meta["software"].startswith("sunline "), meta["software"]
pending = con.execute("SELECT COUNT(*) FROM pointing WHERE status != 'done'").fetchone()[0]
assert pending == 0, f"{pending} pointings not done"
rows = con.execute(
    "SELECT p.set_name, p.set_index, a.n, a.x0, a.y0, a.width, a.height, a.pixels, a.x_px, "
    "a.y_px, a.background_dn FROM acquisition a JOIN pointing p ON p.id = a.pointing_id "
    "ORDER BY a.pointing_id, a.n"
).fetchall()
assert rows, "no acquisitions"
worst = 0.0
for set_name, idx, n, x0, y0, w, h, blob, x, y, bg in rows:
    img = np.frombuffer(blob, "<u2").reshape(h, w).astype(float)
    # A thresholded centre of mass, in full-frame pixels: within a few tenths of a pixel of
    # sunline's profile fit (the two estimators differ by less than that on these spots).
    s = np.clip(img - bg, 0, None)
    s[s < 0.1 * s.max()] = 0
    yy, xx = np.mgrid[0:h, 0:w]
    cx, cy = (s * xx).sum() / s.sum() + x0, (s * yy).sum() / s.sum() + y0
    worst = max(worst, abs(cx - x), abs(cy - y))
    f = fits_dir / set_name / f"{set_name}-{idx:04d}-{n:02d}.fits"
    with fits.open(f) as hdul:
        hd, data = hdul[0].header, hdul[0].data
        assert data.dtype.kind == "u" and data.dtype.itemsize == 2, data.dtype
        assert (data == img).all(), f"{f}: pixels differ from the store"
        assert hd["XORGSUBF"] == x0 and hd["YORGSUBF"] == y0, f
        assert abs(hd["CENTX"] - x) < 1e-9 and abs(hd["CENTY"] - y) < 1e-9, f
assert worst < 0.3, f"numpy centre of mass {worst:.3f} px from sunline's centroid"
# The detector correction: three little-endian f32 maps in the store, the same maps as FITS.
cw, ch, maps = con.execute("SELECT width, height, maps FROM detector_correction").fetchone()
maps = np.frombuffer(maps, "<f4").reshape(3, ch, cw)
for k, name in enumerate(["offset", "rate", "response"]):
    with fits.open(fits_dir / "detector" / f"{name}.fits") as hdul:
        data = hdul[0].data
        want = 1.0 / maps[2] if name == "response" else maps[k]
        assert data.shape == (ch, cw), (name, data.shape)
        assert np.allclose(data, want, rtol=1e-6, atol=0), f"{name}.fits differs from the store"
response = 1.0 / maps[2]
assert 0.995 < response.mean() < 1.005, response.mean()
assert 0.005 < response.std() < 0.02, f"PRNU {response.std():.4f}: the prototype's is 1 %"
with csv_path.open() as fh:
    table = list(csv.DictReader(fh))
assert len(table) == len(rows), (len(table), len(rows))
assert all(abs(float(r["x_px"]) - row[8]) < 1e-9 for r, row in zip(table, rows))
print(f"python sqlite3/numpy/csv/astropy: {len(rows)} acquisitions of {db} read and checked "
      f"(numpy centre of mass within {worst:.3f} px), the detector maps too "
      f"(PRNU {100 * response.std():.2f} %)")
