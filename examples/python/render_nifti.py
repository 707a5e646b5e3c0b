"""Renders a volume file (NIfTI, NRRD, MetaImage, ...) to a PNG from three sides.

    python examples/python/render_nifti.py head.nii.gz head.png [--tf mri-brain] [--units 4]

Needs only the sortfirst package (and numpy); writes the PNG with the standard library.
"""

import argparse
import struct
import zlib

import numpy as np
import sortfirst as sf


def write_png(path, rgb: np.ndarray):
    """An 8-bit RGB PNG of a (height, width, 3) array."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)))
        f.write(chunk(b"IDAT", zlib.compress(raw, 6)))
        f.write(chunk(b"IEND", b""))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("volume")
    p.add_argument("out")
    p.add_argument("--tf", default="mri-brain", help="built-in preset or ParaView preset file")
    p.add_argument("--units", type=int, default=1)
    p.add_argument("--size", type=int, default=384, help="edge of each view in pixels")
    args = p.parse_args()

    vol = sf.open(args.volume)
    print(vol)
    r = sf.Renderer(vol, tf=args.tf, units=args.units, shade=True)
    cam = r.default_camera()
    views = []
    for _ in range(3):
        views.append(r.render(camera=cam, size=(args.size, args.size))[..., :3])
        cam.azimuth(120)
        print(f"{r.last_stats['wall_ms']:.1f} ms on {r.units} unit(s)")
    write_png(args.out, np.concatenate(views, axis=1))
    print("wrote", args.out)


if __name__ == "__main__":
    main()
