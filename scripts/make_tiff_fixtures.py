#!/usr/bin/env python3
"""Write small TIFF, BigTIFF, OME-TIFF and ImageJ test files with tifffile (another writer than
ours) and record what tifffile reads back from them, so the TIFF reader and `hsne-volume info
--json` can be checked against it.

    python3 -m venv /tmp/tiffenv && /tmp/tiffenv/bin/pip install tifffile numpy imagecodecs
    /tmp/tiffenv/bin/python scripts/make_tiff_fixtures.py tests/data

imagecodecs is only needed to write the LZW and PackBits files. The project never depends on
Python; this only regenerates tests/data (the *.tif files and tiff_expected.json).

Every array is read back by tifffile as (Z, C, Y, X) and recorded in the volume's own terms:
dims [X, Y, Z] (x = column, y = row, z = page order), channels, value ranges per channel, the
sum of all values as float32, and a few voxels [x, y, z, c, value] that pin the orientation.
"""
import json
import sys
from pathlib import Path

import numpy as np
import tifffile

out = Path(sys.argv[1] if len(sys.argv) > 1 else "tests/data")
out.mkdir(parents=True, exist_ok=True)
rng = np.random.default_rng(20261220)

# What each file is expected to hold beyond the voxels: channel names and spacing, as tifffile
# reads them from the metadata (None = the file has none; the reader then names the channels
# after the file and takes spacing 1, unitless).
meta = {}


def ramp(shape, dtype, scale=1):
    """Distinct values that change along every axis, so a swapped axis shows."""
    return (np.arange(np.prod(shape)).reshape(shape) * scale).astype(dtype)


# A uint16 z-stack, one page per z (tifffile's own JSON description is ignored).
name = "zstack_u16.tif"
tifffile.imwrite(out / name, ramp((6, 7, 9), np.uint16, 997), photometric="minisblack")
meta[name] = {}

# OME-TIFF, ZCYX float32, three named channels, physical sizes in µm (DimensionOrder XYCZT).
name = "ome_zcyx_f32.ome.tif"
tifffile.imwrite(
    out / name,
    rng.normal(100.0, 30.0, (4, 3, 6, 5)).astype(np.float32),
    metadata={
        "axes": "ZCYX",
        "PhysicalSizeX": 0.65,
        "PhysicalSizeXUnit": "µm",
        "PhysicalSizeY": 0.5,
        "PhysicalSizeYUnit": "µm",
        "PhysicalSizeZ": 2.5,
        "PhysicalSizeZUnit": "µm",
        "Channel": {"Name": ["DAPI", "CD3", "CD20"]},
    },
)
meta[name] = {"ome": True}

# OME-TIFF, CZYX int32 (DimensionOrder XYZCT), LZW-compressed, 16×16 tiles on a 20×18 page,
# sizes in nm (read as µm).
name = "ome_czyx_i32_lzw_tiled.ome.tif"
tifffile.imwrite(
    out / name,
    rng.integers(-(2**30), 2**30, (2, 3, 18, 20), dtype=np.int32),
    compression="lzw",
    tile=(16, 16),
    metadata={
        "axes": "CZYX",
        "PhysicalSizeX": 250.0,
        "PhysicalSizeXUnit": "nm",
        "PhysicalSizeY": 250.0,
        "PhysicalSizeYUnit": "nm",
        "PhysicalSizeZ": 1000.0,
        "PhysicalSizeZUnit": "nm",
        "Channel": {"Name": ["Ki67", "CD45"]},
    },
)
meta[name] = {"ome": True}

# Three samples per pixel stored planar (PlanarConfiguration = 2), uint8.
name = "planar_u8.tif"
tifffile.imwrite(
    out / name,
    rng.integers(0, 255, (3, 3, 5, 8), dtype=np.uint8),
    photometric="minisblack",
    planarconfig="separate",
)
meta[name] = {}

# Four samples per pixel interleaved (chunky), int16, with a horizontal predictor and deflate.
name = "chunky_i16_deflate.tif"
tifffile.imwrite(
    out / name,
    rng.integers(-30000, 30000, (3, 5, 6, 4), dtype=np.int16),
    photometric="minisblack",
    planarconfig="contig",
    compression="zlib",
    predictor=True,
)
meta[name] = {}

# BigTIFF, big-endian, float64.
name = "bigtiff_be_f64.tif"
tifffile.imwrite(
    out / name, rng.normal(-5.0, 1e3, (4, 3, 7)),
    photometric="minisblack",
    bigtiff=True,
    byteorder=">",
)
meta[name] = {}

# uint32 with deflate, values above 2^24 (float32 rounds them), rows in several strips.
name = "deflate_u32.tif"
tifffile.imwrite(
    out / name,
    rng.integers(0, 2**32 - 1, (3, 9, 6), dtype=np.uint32),
    photometric="minisblack",
    compression="zlib",
    rowsperstrip=2,
)
meta[name] = {}

# int8 with LZW and uint8 with PackBits.
name = "lzw_i8.tif"
tifffile.imwrite(
    out / name, ramp((5, 4, 6), np.int8, 3), photometric="minisblack", compression="lzw"
)
meta[name] = {}
name = "packbits_u8.tif"
tifffile.imwrite(
    out / name,
    np.repeat(ramp((2, 6, 3), np.uint8, 11), 4, axis=2),
    photometric="minisblack",
    compression="packbits",
)
meta[name] = {}

# An ImageJ hyperstack: 2 channels × 3 slices, float32, 0.5 × 0.25 µm pixels, 3 µm slices.
name = "imagej_hyperstack.tif"
tifffile.imwrite(
    out / name,
    rng.uniform(0, 1, (3, 2, 4, 5)).astype(np.float32),
    imagej=True,
    resolution=(2.0, 4.0),
    metadata={"axes": "ZCYX", "spacing": 3.0, "unit": "um"},
)
meta[name] = {"imagej": True}

# Non-finite samples: NaN, +Inf, -Inf in a float32 stack.
name = "nonfinite_f32.tif"
bad = rng.normal(0, 1, (2, 3, 4)).astype(np.float32)
bad[0, 0, 0] = np.nan
bad[1, 2, 3] = np.inf
bad[1, 0, 1] = -np.inf
tifffile.imwrite(out / name, bad, photometric="minisblack")
meta[name] = {}


def zcyx(series):
    """The series as a (Z, C, Y, X) array: pages (Z, or I/Q as tifffile calls plain stacks) and
    channels (C, or samples S)."""
    data = series.asarray()
    axes = series.axes
    if "C" in axes and "S" in axes:
        raise ValueError(f"both C and S in {axes}")
    wanted = []
    for group in ("ZIQ", "CS", "Y", "X"):
        found = [a for a in axes if a in group]
        if len(found) > 1:
            raise ValueError(f"{axes}: several of {group}")
        if not found:
            data = data[..., np.newaxis]
            axes += group[0]
            found = [group[0]]
        wanted.append(axes.index(found[0]))
    return np.transpose(data, wanted)


def ome_facts(tif):
    pixels = tifffile.xml2dict(tif.ome_metadata)["OME"]["Image"]["Pixels"]
    channels = pixels["Channel"]
    channels = channels if isinstance(channels, list) else [channels]
    units = [pixels.get(f"PhysicalSize{a}Unit", "µm") for a in "XYZ"]
    scale = {"µm": 1.0, "nm": 1e-3}
    return {
        "channel_names": [c["Name"] for c in channels],
        "spacing": [pixels[f"PhysicalSize{a}"] * scale[u] for a, u in zip("XYZ", units)],
        "spacing_unit": "um",
        "dimension_order": pixels["DimensionOrder"],
    }


def imagej_facts(tif):
    page = tif.pages[0]
    ij = tif.imagej_metadata
    xres = page.tags["XResolution"].value
    yres = page.tags["YResolution"].value
    return {
        "channel_names": None,
        "spacing": [xres[1] / xres[0], yres[1] / yres[0], float(ij["spacing"])],
        "spacing_unit": {"um": "um", "micron": "um"}[ij["unit"]],
    }


expected = {}
for name, facts in sorted(meta.items()):
    with tifffile.TiffFile(out / name) as tif:
        series = tif.series[0]
        data = zcyx(series).astype(np.float64)
        z, c, y, x = data.shape
        if facts.get("ome"):
            facts = ome_facts(tif)
        elif facts.get("imagej"):
            facts = imagej_facts(tif)
        else:
            facts = {"channel_names": None, "spacing": [1.0, 1.0, 1.0], "spacing_unit": "unitless"}
        page = tif.pages[0]
        as32 = data.astype(np.float32)
        finite = np.isfinite(as32)
        picks = [(0, 0, 0, 0), (x - 1, 0, 0, 0), (0, y - 1, 0, 0), (0, 0, z - 1, 0),
                 (x - 1, y - 1, z - 1, c - 1), (x // 2, y // 3, z // 2, c // 2)]
        expected[name] = {
            "dims": [x, y, z],
            "voxels": x * y * z,
            "channels": c,
            **facts,
            "dtype": str(series.dtype),
            "pages": len(tif.pages),
            "bigtiff": tif.is_bigtiff,
            "byteorder": tif.byteorder,
            "compression": tifffile.COMPRESSION(page.compression).name.lower(),
            "planarconfig": {1: "contig", 2: "separate"}[int(page.planarconfig)],
            "samples_per_pixel": page.samplesperpixel,
            "tiled": page.is_tiled,
            # Where the last pixel data ends: a file cut before it is truncated.
            "data_end": max(
                o + n for p in tif.pages for o, n in zip(p.dataoffsets, p.databytecounts)
            ),
            "nonfinite": int(np.count_nonzero(~finite)),
            "ranges": [
                [float(np.min(as32[:, k][finite[:, k]])), float(np.max(as32[:, k][finite[:, k]]))]
                for k in range(c)
            ],
            # float32 values summed in float64, non-finite ones counted as 0.
            "sum": float(np.where(finite, as32, 0).astype(np.float64).sum()),
            # [x, y, z, c, value]; a non-finite value is null (the reader refuses it, or
            # makes it 0 with --replace-non-finite).
            "voxels_xyzc": [
                [px, py, pz, pc, float(v) if np.isfinite(v) else None]
                for px, py, pz, pc in picks
                for v in [as32[pz, pc, py, px]]
            ],
        }
    size = (out / name).stat().st_size
    assert size < 40_000, f"{name} is {size} bytes"
(out / "tiff_expected.json").write_text(
    json.dumps(expected, indent=1, ensure_ascii=False, allow_nan=False) + "\n"
)
total = sum((out / n).stat().st_size for n in expected)
print(f"wrote {len(expected)} files ({total} bytes) and tiff_expected.json to {out}")
