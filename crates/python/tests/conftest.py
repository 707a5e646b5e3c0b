"""Shared fixtures: the `sortfirst` command line (the reference the package must equal), PNG
reading, and small volumes written to disk."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[3]


def cli_binary() -> str:
    """The command line: $SORTFIRST_BIN, else the repository's release or debug build, else
    `sortfirst` on PATH."""
    candidates = [os.environ.get("SORTFIRST_BIN")]
    candidates += [str(REPO / "target" / p / "sortfirst") for p in ("release", "debug")]
    candidates.append(shutil.which("sortfirst"))
    for c in candidates:
        if c and Path(c).is_file():
            return c
    pytest.fail(
        "no sortfirst binary to compare against: build it (cargo build -p sortfirst-cli) or set SORTFIRST_BIN"
    )


@pytest.fixture(scope="session")
def cli():
    """Runs the command line with arguments; fails the test with its stderr on error."""
    binary = cli_binary()

    def run(*args):
        p = subprocess.run([binary, *map(str, args)], capture_output=True, text=True)
        if p.returncode != 0:
            pytest.fail(f"sortfirst {' '.join(map(str, args))} failed:\n{p.stderr}")
        return p.stdout

    return run


def read_png_rgb(path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.mode == "RGB", im.mode
        return np.asarray(im)


@pytest.fixture(scope="session")
def phantom(tmp_path_factory, cli):
    """A Shepp-Logan phantom (u8, 64 x 56 x 48) written by `sortfirst generate` as NRRD."""
    path = tmp_path_factory.mktemp("phantom") / "phantom.nrrd"
    cli("generate", "shepp-logan", "--dims", "64,56,48", "-o", path)
    return path


def write_nrrd(path, array_zyx: np.ndarray, spacing_xyz):
    """A raw little-endian NRRD of a C-ordered (z, y, x) array (x varies fastest on disk)."""
    types = {np.uint8: "uint8", np.uint16: "uint16", np.int16: "int16", np.float32: "float"}
    nz, ny, nx = array_zyx.shape
    header = (
        "NRRD0004\n"
        f"type: {types[array_zyx.dtype.type]}\n"
        "dimension: 3\n"
        f"sizes: {nx} {ny} {nz}\n"
        f"spacings: {' '.join(map(str, spacing_xyz))}\n"
        "encoding: raw\n"
        "endian: little\n\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode())
        f.write(np.ascontiguousarray(array_zyx).astype(array_zyx.dtype.newbyteorder("<")).tobytes())
