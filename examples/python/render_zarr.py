"""Renders a 3-D array read with zarr (any zarr array: a local directory, or OME-Zarr's level
0) as a numpy array, with the spacing given in the array's axis order.

    python examples/python/render_zarr.py volume.zarr out.png [--spacing 2,0.5,0.5]

Needs `pip install zarr`. Without a path it writes a small zarr array first and renders that.
"""

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import sortfirst as sf

sys.path.insert(0, str(Path(__file__).parent))
from render_nifti import write_png  # noqa: E402

try:
    import zarr
except ImportError:
    sys.exit("this example reads zarr arrays: pip install zarr")


def demo_array(path):
    """A zarr array (z, y, x) of two overlapping shells."""
    z, y, x = np.meshgrid(*[np.linspace(-1, 1, n) for n in (64, 96, 96)], indexing="ij")
    r1 = np.sqrt(x**2 + y**2 + z**2)
    r2 = np.sqrt((x - 0.4) ** 2 + y**2 + (z + 0.2) ** 2)
    data = (200 * np.exp(-((r1 - 0.7) ** 2) / 0.005) + 120 * np.exp(-((r2 - 0.4) ** 2) / 0.003)).clip(0, 255)
    a = zarr.create_array(store=str(path), shape=data.shape, chunks=(32, 32, 32), dtype="uint8")
    a[:] = data.astype(np.uint8)
    return str(path)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("array", nargs="?", help="a zarr array (default: a generated one)")
    p.add_argument("out", nargs="?", default="zarr.png")
    p.add_argument("--spacing", default="1,1,1", help="z,y,x spacing (the array's order)")
    args = p.parse_args()

    path = args.array or demo_array(Path(tempfile.mkdtemp()) / "shells.zarr")
    array = np.asarray(zarr.open_array(path, mode="r")[:])  # (z, y, x)
    spacing = tuple(float(s) for s in args.spacing.split(","))
    vol = sf.Volume(array, spacing=spacing, axes="zyx")
    # Faint shells, lit: the inner one shows through the outer one.
    tf = sf.TransferFunction.from_points([0, 0.2, 0.4, 0.9, 255, 1.0, 0.9, 0.6], [40, 0.0, 0.5, 0.0, 255, 0.25, 0.5, 0.0])
    r = sf.Renderer(vol, tf=tf, units=2, shade=True)
    img = r.render(camera=r.default_camera().elevation(20), size=(512, 512))
    write_png(args.out, img[..., :3])
    print(f"{vol} -> {args.out} in {r.last_stats['wall_ms']:.1f} ms")


if __name__ == "__main__":
    main()
