"""The other direction of check_fits.py: astropy and tifffile write image files the way users'
cameras and scripts do, and `sunline centroid` must read them and find the spot where it is.
Each file holds the same 64 x 64 frame (a flat-topped spot centred at (31.5 + dx, 27.5 + dy)
on a background of 100). FITS: a primary-HDU image in each pixel type astropy writes
(unsigned and signed 16-bit, 32-bit integer, float32, float64, scaled 8-bit), and a
multi-extension file (an empty primary HDU carrying the window corner and the gain, a table,
then the image as an ImageHDU). TIFF: 8 and 16-bit, float32, deflate-compressed with a
predictor, tiled, big-endian. Refused by name, not misread: a tile-compressed FITS image and
a TIFF stack of two frames.
Usage: python3 ci/check_reading.py SUNLINE_BINARY WORKDIR"""
import json
import subprocess
import sys
from pathlib import Path

import astropy
import numpy as np
import tifffile
from astropy.io import fits

sunline, work = sys.argv[1], Path(sys.argv[2])
work.mkdir(parents=True, exist_ok=True)

# A spot of radius 3 px, its edge pixels partly lit (area-weighted by 8 x 8 sub-samples).
dx, dy = 0.23, -0.31
cx, cy = 31.5 + dx, 27.5 + dy
yy, xx = np.mgrid[0:64, 0:64]
sub = (np.arange(8) + 0.5) / 8 - 0.5
lit = np.zeros((64, 64))
for sy in sub:
    for sx in sub:
        lit += ((xx + sx - cx) ** 2 + (yy + sy - cy) ** 2 <= 3.0**2) / 64
rng = np.random.default_rng(2004)
frame = 100 + 2000 * lit + rng.normal(0, 2, (64, 64))

files = {
    "u16.fits": fits.PrimaryHDU(np.round(frame).astype(np.uint16)),
    "i16.fits": fits.PrimaryHDU(np.round(frame).astype(np.int16)),
    "i32.fits": fits.PrimaryHDU(np.round(frame).astype(np.int32)),
    "f32.fits": fits.PrimaryHDU(frame.astype(np.float32)),
    "f64.fits": fits.PrimaryHDU(frame),
}
# 8-bit, scaled: stored (v - 90) / 10, BZERO 90, BSCALE 10.
scaled = fits.PrimaryHDU(np.clip(np.round((frame - 90) / 10), 0, 255).astype(np.uint8))
scaled.header["BZERO"], scaled.header["BSCALE"] = 90.0, 10.0
files["u8-scaled.fits"] = scaled
for name, hdu in files.items():
    hdu.writeto(work / name, overwrite=True)

primary = fits.PrimaryHDU()
primary.header["XORGSUBF"], primary.header["YORGSUBF"] = 100, 200
primary.header["FRAMEW"], primary.header["FRAMEH"] = 512, 512
primary.header["GAIN"] = 5.0
table = fits.BinTableHDU.from_columns([fits.Column(name="t", format="D", array=np.arange(4.0))])
image = fits.ImageHDU(np.round(frame).astype(np.uint16), name="SCI")
fits.HDUList([primary, table, image]).writeto(work / "mef.fits", overwrite=True)
fits.CompImageHDU(np.round(frame).astype(np.uint16)).writeto(work / "tiled.fits", overwrite=True)

u16 = np.round(frame).astype(np.uint16)
tiffs = {
    "u16.tif": dict(data=u16),
    "u8.tif": dict(data=np.clip(np.round(frame / 10), 0, 255).astype(np.uint8)),
    "f32.tif": dict(data=frame.astype(np.float32)),
    "deflate.tif": dict(data=u16, compression="zlib", predictor=True),
    "tiled.tif": dict(data=u16, tile=(32, 32)),
    "big-endian.tif": dict(data=u16, byteorder=">"),
}
for name, args in tiffs.items():
    tifffile.imwrite(work / name, **args)
tifffile.imwrite(work / "stack.tif", np.stack([u16, u16]))

names = list(files) + ["mef.fits"] + list(tiffs)
run = subprocess.run(
    [sunline, "centroid", "--json", *[str(work / n) for n in names]],
    capture_output=True, text=True,
)
assert run.returncode == 0, run.stderr
lines = [json.loads(line) for line in run.stdout.splitlines()]
assert len(lines) == len(names), run.stdout
for name, r in zip(names, lines):
    assert r["file"].endswith(name), r
    assert len(r["spots"]) == 1, r
    s = r["spots"][0]
    ox, oy = (100, 200) if name == "mef.fits" else (0, 0)
    # 8-bit steps of 10 DN are coarse; the others carry the frame to within rounding.
    tol = 0.05 if name.startswith("u8") else 0.02
    err = max(abs(s["x"] - ox - cx), abs(s["y"] - oy - cy))
    assert err < tol, f"{name}: ({s['x']}, {s['y']}) for ({cx + ox}, {cy + oy}): {err:.4f} px"
    print(f"{name}: {r['width']}x{r['height']}, spot at ({s['x']:.4f}, {s['y']:.4f}), {err:.4f} px off")

for name, why in [("tiled.fits", "ZIMAGE"), ("stack.tif", "page 2")]:
    refused = subprocess.run([sunline, "centroid", str(work / name)], capture_output=True, text=True)
    assert refused.returncode != 0, refused.stdout
    assert name in refused.stderr and why in refused.stderr, refused.stderr
    print(f"{name} refused: {refused.stderr.strip()}")
print(
    f"astropy {astropy.__version__}, tifffile {tifffile.__version__}: {len(names)} files they "
    "wrote read and centroided by sunline, two refused by name"
)
