"""Develop a camera RAW file linearly into an OpenEXR observation for ``sssfit locate`` and ``sssfit fit``.

A camera's JPEG, or a RAW file developed the usual way, is not radiance: a tone curve, a gamma,
auto-brightness, highlight recovery, denoising and sharpening have all been applied, and a fit of it
biases every coefficient. This develops the sensor's values and nothing else, with rawpy (LibRaw):

1. ``postprocess`` with ``gamma=(1, 1)`` (no curve), ``no_auto_bright=True``, ``output_bps=16``,
   ``user_flip=0`` (the sensor's orientation), ``use_camera_wb`` (the camera's white balance: a fixed
   gain per channel, which a free exposure per channel absorbs anyway), ``output_color`` raw (no colour
   matrix mixing the channels), ``no_auto_scale`` off so that the black level is subtracted and the white
   level scaled to 65535 by LibRaw from the file's own metadata, ``half_size`` optional (2 x 2 binning of
   the Bayer mosaic instead of interpolation: each output pixel then averages its own square).
2. The 16-bit values scaled to [0, 1] and written as float EXR channels R, G, B, with the white level
   (1 after scaling, less a margin) printed for ``--saturation``.

Then, for example:

    python python/examples/develop_raw.py photo.CR3 --out photo.exr --half-size
    sssfit locate --observed photo.exr --radius 10 --light-angle 45 --crop crop.exr --bin 2 \\
        --saturation 0.98 --out scene.toml
    sssfit fit --scene scene.toml --observed crop.exr --model directional --exposure free \\
        --offset free --saturation 0.98 --report fit.json

rawpy is an optional extra (``pip install rawpy``); this example is not run by the tests (no RAW file is
kept in the repository). docs/photographs.md, "A real camera", says what else a measurement needs.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import sssfit


def develop(path: str, half_size: bool) -> np.ndarray:
    """The RAW file's linear values, (height, width, 3) in [0, 1]."""
    try:
        import rawpy
    except ImportError:
        sys.exit("develop_raw.py needs rawpy: pip install rawpy")
    with rawpy.imread(path) as raw:
        print(
            f"{path}: black levels {list(raw.black_level_per_channel)}, white level {raw.white_level}, "
            f"camera white balance {list(raw.camera_whitebalance)}",
            file=sys.stderr,
        )
        rgb = raw.postprocess(
            gamma=(1, 1),
            no_auto_bright=True,
            output_bps=16,
            user_flip=0,
            use_camera_wb=True,
            output_color=rawpy.ColorSpace.raw,
            half_size=half_size,
            highlight_mode=rawpy.HighlightMode.Clip,
            no_auto_scale=False,
        )
    return rgb.astype(np.float64) / 65535.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("raw", help="the camera RAW file (any format LibRaw reads)")
    ap.add_argument("--out", required=True, help="the OpenEXR observation to write")
    ap.add_argument("--half-size", action="store_true", help="2 x 2 binning of the Bayer mosaic")
    args = ap.parse_args(argv)
    rgb = develop(args.raw, args.half_size)
    sssfit.write_exr(args.out, {name: rgb[..., c] for c, name in enumerate("RGB")})
    clipped = int((rgb >= 1.0).any(axis=-1).sum())
    print(
        f"wrote {args.out} ({rgb.shape[1]} x {rgb.shape[0]} pixels); {clipped} pixels at the white level: "
        f"give --saturation a little below 1 (e.g. 0.98)",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
