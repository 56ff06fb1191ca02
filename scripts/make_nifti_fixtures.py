#!/usr/bin/env python3
"""Write small NIfTI test files with nibabel (another writer than ours) and record what
nibabel reads back from them, so `hsne-volume info --json` can be checked against it.

    python3 -m venv /tmp/nib && /tmp/nib/bin/pip install nibabel numpy
    /tmp/nib/bin/python scripts/make_nifti_fixtures.py tests/data

The project never depends on Python; this only regenerates tests/data.
"""
import json
import sys
from pathlib import Path

import nibabel as nib
import numpy as np

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tests/data")
out.mkdir(parents=True, exist_ok=True)
rng = np.random.default_rng(20261212)


def save(name, data, zooms=(1.0, 1.0, 1.0), dtype=None, units="mm", slope_inter=None):
    affine = np.diag([*zooms, 1.0])
    img = nib.Nifti1Image(data, affine)
    if dtype is not None:
        img.header.set_data_dtype(dtype)
    img.header.set_zooms(tuple(zooms) + tuple(1.0 for _ in data.shape[3:]))
    img.header.set_xyzt_units(xyz=units)
    if slope_inter is not None:
        img.header.set_slope_inter(*slope_inter)
    nib.save(img, out / name)


# 4D int16 with more than 60 channels, gzip-compressed.
save("int16_4d_64ch.nii.gz", rng.integers(-2000, 30000, (6, 5, 4, 64), dtype=np.int16))
# uint16 3D, the usual microscopy type.
save("uint16_3d.nii.gz", rng.integers(0, 65535, (7, 6, 5), dtype=np.uint16))
# float64 3D, uncompressed, anisotropic spacing in micrometres.
save("float64_aniso.nii", rng.normal(3.5, 2.0, (5, 4, 3)), zooms=(0.5, 0.75, 2.0), units="micron")
# Float data stored as int16: nibabel picks scl_slope/scl_inter itself (slope != 1).
save("scaled_int16.nii.gz", rng.uniform(-1000.5, 3000.25, (6, 6, 4)), dtype=np.int16)
# Explicit scaling on uint8 data.
save("uint8_slope.nii", rng.integers(0, 255, (4, 4, 4), dtype=np.uint8), slope_inter=(0.25, -3.0))
# int32 and float32 4D with two channels.
save("int32_3d.nii.gz", rng.integers(-100000, 100000, (5, 5, 5), dtype=np.int32))
save("float32_4d.nii.gz", rng.normal(0, 1, (5, 5, 5, 2)).astype(np.float32))
# A second channel file on the int32 file's grid, and one on another grid.
save("float32_5x5x5.nii.gz", rng.normal(10, 1, (5, 5, 5)).astype(np.float32))
# Labels for the 5×5×5 grid.
save("labels_5x5x5.nii.gz", rng.integers(0, 4, (5, 5, 5), dtype=np.uint8))
# NaN and Inf voxels: three non-finite values.
nan = rng.normal(0, 1, (4, 4, 4)).astype(np.float32)
nan[0, 0, 0] = np.nan
nan[1, 2, 3] = np.inf
nan[3, 3, 3] = -np.inf
save("nonfinite.nii.gz", nan)

expected = {}
for path in sorted(out.glob("*.nii*")):
    img = nib.load(path)
    data = img.get_fdata(dtype=np.float64)
    spatial = data.shape[:3] + (1,) * (3 - min(3, data.ndim))
    channels = int(np.prod(data.shape[3:])) if data.ndim > 3 else 1
    flat = data.reshape(spatial + (channels,), order="F")
    finite = np.where(np.isfinite(flat), flat, np.nan)
    expected[path.name] = {
        "dims": [int(d) for d in spatial],
        "voxels": int(np.prod(spatial)),
        "channels": channels,
        "spacing": [float(z) for z in img.header.get_zooms()[:3]],
        "ranges": [
            [float(np.nanmin(finite[..., c])), float(np.nanmax(finite[..., c]))]
            for c in range(channels)
        ],
        "datatype": str(img.get_data_dtype()),
        # nibabel moves the header's scaling into the array proxy when it loads.
        "scl_slope": float(img.dataobj.slope),
        "scl_inter": float(img.dataobj.inter),
        "nonfinite": int(np.count_nonzero(~np.isfinite(data))),
    }
(out / "nibabel_expected.json").write_text(json.dumps(expected, indent=1) + "\n")
print(f"wrote {len(expected)} files and nibabel_expected.json to {out}")
