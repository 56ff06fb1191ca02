#!/usr/bin/env python3
"""Check `export --segmentation` with another tool's reader: nibabel opens the label volume
with the data's grid and affine (followed through --crop and --downsample), and its counts
match the table written beside it.

    python3 -m venv /tmp/nib && /tmp/nib/bin/pip install nibabel numpy
    /tmp/nib/bin/python scripts/check_segmentation.py target/release/hsne-volume [DATA.nii.gz...]

Without DATA the input is written here by nibabel: three smooth channels on a 24x20x16 grid
with an oblique affine (rotation, anisotropic spacing, an origin off zero) and zero padding
that --mask auto leaves out, taken through --crop 2:22,2:18,0:16 --downsample 2 --mask auto.
DATA (one or more NIfTI files on one grid, e.g. a real scan) goes through --downsample 3
--mask auto instead. Exits non-zero on the first mismatch.
"""
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import nibabel as nib
import numpy as np

binary = sys.argv[1] if len(sys.argv) > 1 else "target/release/hsne-volume"
given = [Path(a).resolve() for a in sys.argv[2:]]


def run(*args):
    result = subprocess.run([binary, *args], capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{result.stderr}")
    return result


def write_oblique(path):
    """Writes the synthetic input; returns its affine and grid."""
    shape = (24, 20, 16)
    x, y, z = np.meshgrid(*[np.linspace(-1, 1, n) for n in shape], indexing="ij")
    channels = [
        np.exp(-((x - 0.3) ** 2 + y**2 + z**2) * 4),
        np.exp(-((x + 0.3) ** 2 + (y - 0.2) ** 2 + z**2) * 4),
        (x + 1) * (y + 1) / 4,
    ]
    data = np.stack(channels, axis=-1).astype(np.float32) * 100
    data[-4:] = 0  # padding inside the crop, for --mask auto
    theta = np.deg2rad(20)
    rotation = np.array(
        [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]]
    )
    affine = np.eye(4)
    affine[:3, :3] = rotation @ np.diag([0.9, 1.1, 2.0])
    affine[:3, 3] = [-40.5, 12.25, -30.0]
    img = nib.Nifti1Image(data, affine)
    img.header.set_xyzt_units(xyz="mm")
    nib.save(img, path)
    return affine, shape


with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    if given:
        sources = [str(p) for p in given]
        first = nib.load(given[0])
        affine, source_shape = first.affine, first.shape[:3]
        grid = ["--downsample", "3", "--mask", "auto"]
        offset, factor = np.zeros(3), 3
    else:
        source = tmp / "oblique.nii.gz"
        affine, _ = write_oblique(source)
        sources = [str(source)]
        grid = ["--crop", "2:22,2:18,0:16", "--downsample", "2", "--mask", "auto"]
        offset, factor = np.array([2, 2, 0]), 2
        source_shape = (20, 16, 16)
    expected_shape = tuple(-(-n // factor) for n in source_shape)
    common = [*sources, *grid, "--cache", str(tmp / "cache"), "--tsne-iterations", "200"]
    run("export", *common, "--embedding", str(tmp / "e.npy"))
    embedding = np.load(tmp / "e.npy")
    lo, hi = embedding.min(axis=0), embedding.max(axis=0)
    preset = {
        "version": 1,
        "name": "left half",
        "widgets": [
            {
                "kind": "rectangle",
                "min": [float(lo[0]) - 1, float(lo[1]) - 1],
                "max": [float(lo[0] + hi[0]) / 2, float(hi[1]) + 1],
                "colour": [1, 0, 0],
                "opacity": 1,
            }
        ],
    }
    (tmp / "p.json").write_text(json.dumps(preset))
    seg_path = tmp / "seg.nii.gz"
    run("export", *common, "--segmentation", str(seg_path), "--tf", str(tmp / "p.json"))

    seg = nib.load(seg_path)
    values = np.asarray(seg.dataobj)
    assert seg.shape == expected_shape, f"grid {seg.shape}, expected {expected_shape}"
    assert np.issubdtype(values.dtype, np.integer), f"dtype {values.dtype}"
    # A crop from `offset`, then blocks of `factor`: coarse voxel i sits at the centre of its
    # block, offset + factor·i + (factor − 1)/2.
    to_source = np.diag([float(factor)] * 3 + [1.0])
    to_source[:3, 3] = offset + (factor - 1) / 2
    want = affine @ to_source
    assert np.allclose(seg.affine, want, atol=1e-4), f"affine\n{seg.affine}\nexpected\n{want}"
    assert set(np.unique(values)) <= {0, 1}, f"labels {np.unique(values)}"

    with open(tmp / "seg.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["widget"] for r in rows] == ["0", "1"], rows
    inside = int(rows[1]["voxels"])
    assert inside == int((values == 1).sum()), f"table {inside}, file {(values == 1).sum()}"
    modelled = sum(int(r["voxels"]) for r in rows)
    assert modelled < values.size, f"{modelled} modelled of {values.size}: the mask kept the padding"
    assert 0 < inside < modelled, f"the widget should cover part of the volume: {rows}"
    spacing = np.abs(np.linalg.det(want[:3, :3]))
    # volume_mm3, volume_um3, … or volume_voxel_units3 when the file names no unit.
    (volume_column,) = [c for c in rows[1] if c.startswith("volume_")]
    assert np.isclose(float(rows[1][volume_column]), inside * spacing, rtol=1e-4)
    print(
        f"ok: {seg.shape} grid, affine as expected, widget 1 {inside} of {modelled} modelled "
        f"voxels ({values.size} on the grid), {volume_column} {rows[1][volume_column]}"
    )
