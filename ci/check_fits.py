"""Reads `sunline simulate` output with astropy: the independent check that our FITS files
are what astropy users expect (unsigned 16-bit as BITPIX 16 + BZERO 32768, the header keys
the issue names, the window corner). Usage: python3 ci/check_fits.py DIR WINDOW"""
import json
import sys
from pathlib import Path

from astropy.io import fits

out, window = Path(sys.argv[1]), int(sys.argv[2])
run = json.loads((out / "run.json").read_text())
assert run["frames"], "no frames"
for name in run["frames"]:
    with fits.open(out / name) as hdul:
        h, data = hdul[0].header, hdul[0].data
        assert data.dtype.kind == "u" and data.dtype.itemsize == 2, data.dtype
        assert data.shape == (window, window), data.shape
        for key in ("ALPHA", "BETA", "EXPTIME", "SEED", "XORGSUBF", "YORGSUBF", "EGAIN"):
            assert key in h, f"{name}: {key} missing"
        assert h["ALPHA"] == run["alpha_deg"] and h["BETA"] == run["beta_deg"]
        assert h["XORGSUBF"] == run["window"][0] and h["YORGSUBF"] == run["window"][1]
        # The spot is in the window, well above the background.
        assert data.max() > 10 * max(1, int(sorted(data.ravel())[data.size // 2])), "no spot"
print(f"astropy {fits.__name__}: {len(run['frames'])} frames of {out} read and checked")
