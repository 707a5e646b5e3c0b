//! The store is plain Zarr v3 and an OME-Zarr v0.5 image: ome-zarr-models validates it,
//! zarr-python reads every level back (level 0's array[k, j, i] == sample (i, j, k); level 1
//! the rounded mean of 2×2×2 blocks) and the sortfirst attributes, for every codec; an OME-Zarr
//! image zarr-python writes converts to a store with its spacing and origin.
//!
//! Needs python3 with zarr >= 3, numpy and ome-zarr-models (`pip install "zarr>=3"
//! ome-zarr-models`), so the tests are
//! `#[ignore]`d for `cargo test` on a machine with Rust alone and selected by name in CI
//! (`.ci/run`: `-- --ignored python_zarr`), where they fail, not skip, without zarr: CI cannot
//! pass while the store is unreadable by other tools.

mod common;

use common::assert_store_matches;
use sortfirst_store::{convert, convert_volume, export, BrickStore, Codec, StoreError};
use sortfirst_volume::{formats, ScalarType, Volume, VolumeHeader, VoxelData};
use std::path::Path;
use std::process::Command;

const INSTALL: &str = r#"pip install "zarr>=3" ome-zarr-models"#;

const SCRIPT: &str = r#"
import json, sys
try:
    import numpy as np
    import zarr
except ImportError as e:
    sys.exit(f"cannot import zarr ({e}): run: pip install \"zarr>=3\"")
if int(zarr.__version__.split(".")[0]) < 3:
    sys.exit(f"zarr {zarr.__version__} reads no Zarr v3: run: pip install \"zarr>=3\"")
try:
    from ome_zarr_models.v05.image import Image
except ImportError as e:
    sys.exit(f"cannot import ome_zarr_models ({e}): run: pip install ome-zarr-models")
store, raw, nx, ny, nz = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
g = zarr.open_group(store, mode="r")
# A valid OME-Zarr v0.5 image: levels 0, 1, ... finest first, scale and translation each.
ome = Image.from_zarr(g).attributes.ome.multiscales[0]
paths = [d.path for d in ome.datasets]
assert paths == [str(n) for n in range(g.attrs["sortfirst"]["levels"])] and len(paths) >= 2, paths
assert [a.name for a in ome.axes] == ["z", "y", "x"]
# A volume placed in the scanner's frame (an affine, RAS millimetres) has axes in millimetres.
unit = "millimeter" if g["0"].attrs["sortfirst"].get("affine") else None
assert [a.unit for a in ome.axes] == [unit] * 3, ([a.unit for a in ome.axes], unit)
a = g["0"]
assert a.metadata.dimension_names == ("z", "y", "x"), a.metadata.dimension_names
assert a.shape == (nz, ny, nx), a.shape
assert a.dtype == np.uint16, a.dtype
want = np.fromfile(raw, dtype="<u2").reshape(nz, ny, nx)
got = a[:]
assert (got == want).all(), "samples differ"
assert got[2, 1, 3] == want.ravel()[3 + nx * (1 + ny * 2)]
# Level 1: each sample the mean of its 2x2x2 block (fewer at odd faces), half away from zero.
pad = [(0, -s % 2) for s in want.shape]
total = np.pad(want.astype(np.float64), pad).reshape(-1, 2, (ny + 1) // 2, 2, (nx + 1) // 2, 2).sum(axis=(1, 3, 5))
count = np.pad(np.ones(want.shape), pad).reshape(total.shape[0], 2, total.shape[1], 2, total.shape[2], 2).sum(axis=(1, 3, 5))
assert (g["1"][:] == np.floor(total / count + 0.5)).all(), "level 1 is not the mean of level 0"
scale0, scale1 = (d.coordinateTransformations[0].scale for d in ome.datasets[:2])
assert list(scale1) == [2 * s for s in scale0], (scale0, scale1)
meta = a.attrs["sortfirst"]
assert meta["dims"] == [nx, ny, nz], meta["dims"]
assert meta["scalar_type"] == "u16"
lo, hi = meta["value_range"]
assert (lo, hi) == (float(want.min()), float(want.max())), (lo, hi)
bins = [int(s, 16) for s in meta["bricks"]["bins"]]
assert len(bins) == len(meta["bricks"]["ranges"]) > 0
# Bin 255 (the volume's maximum) is in some brick's mask, bin 0 (its minimum) too.
assert any(b >> 255 & 1 for b in bins) and any(b & 1 for b in bins)
# The checksum, recomputed as crate::metadata documents it.
import hashlib, struct
def canonical(m):
    out = bytearray()
    u = lambda v: out.extend(struct.pack("<Q", v))
    f = lambda x: out.extend(struct.pack("<f", x))
    u(m["format_version"])
    for d in m["dims"]: u(d)
    name = m["scalar_type"].encode()
    u(len(name)); out.extend(name)
    for x in m["spacing"] + m["origin"]: f(x)
    out.extend(struct.pack("<dd", m["value_scale"]["slope"], m["value_scale"]["intercept"]))
    for x in m["value_range"]: f(x)
    for v in (m["brick_size"], m["ghost"], m["n_bins"], *m["bricks"]["counts"], len(m["bricks"]["bins"])): u(v)
    for s, r in zip(m["bricks"]["bins"], m["bricks"]["ranges"]):
        mask = int(s, 16)
        for w in range(4): u(mask >> (64 * w) & (2**64 - 1))
        for x in r: f(x)
    if m["format_version"] >= 3:
        if "affine" in m:
            u(1)
            for row in m["affine"]: out.extend(struct.pack("<4d", *row))
        else:
            u(0)
    return bytes(out)
want_sum = "sha256:" + hashlib.sha256(canonical(meta)).hexdigest()
assert meta["checksum"] == want_sum, (meta["checksum"], want_sum)
print("zarr", zarr.__version__, "OK")
"#;

/// Writes plain Zarr v3 arrays (no sortfirst attributes) with zarr-python: one per type with
/// chunks unlike any brick (and, for u8, an all-zero chunk zarr-python does not write), the
/// samples beside each as raw little-endian bytes; and arrays sortfirst cannot read.
const WRITE_PLAIN: &str = r#"
import sys
try:
    import numpy as np
    import zarr
except ImportError as e:
    sys.exit(f"cannot import zarr ({e}): run: pip install \"zarr>=3\"")
d, (nx, ny, nz) = sys.argv[1], map(int, sys.argv[2:5])
k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
base = (i * 7 + j * 13 + k * 29) % 50 + np.where((i * 5 + j * 3 + k) % 17 == 0, 150, 0)
for name, dtype, vals in [("u8", "uint8", base), ("u16", "uint16", base * 200 + 3),
                          ("i16", "int16", base * 100 - 1024), ("f32", "float32", base * 0.013 - 0.4)]:
    vals = vals.astype(dtype)
    if name == "u8":
        vals[:4, :3, :5] = 0
    a = zarr.create_array(f"{d}/{name}.zarr", shape=(nz, ny, nx), chunks=(4, 3, 5), dtype=dtype)
    a[:] = vals
    vals.astype("<" + vals.dtype.str[1:]).tofile(f"{d}/{name}.bin")
zarr.create_array(f"{d}/flat.zarr", shape=(4, 5), dtype="uint8")[:] = 1
zarr.create_array(f"{d}/i32.zarr", shape=(3, 3, 3), dtype="int32")[:] = 1
g = zarr.open_group(f"{d}/group.zarr", mode="w")
g.create_array("head", shape=(3, 3, 3), dtype="uint8")[:] = 1
# An OME-Zarr v0.5 image as another tool writes one: two levels, anisotropic spacing, an origin.
img = zarr.open_group(f"{d}/image.ome.zarr", mode="w", zarr_format=3)
for level, step in enumerate((1, 2)):
    a = img.create_array(str(level), shape=(nz, (ny + step - 1) // step, (nx + step - 1) // step), chunks=(3, 3, 3),
                         dtype="uint16", dimension_names=("z", "y", "x"))
    a[:] = (base * 200 + 3).astype("uint16")[:, ::step, ::step]
def dataset(level, step):
    return {"path": str(level), "coordinateTransformations": [
        {"type": "scale", "scale": [2.0, 1.0 * step, 0.5 * step]}, {"type": "translation", "translation": [10.0, -4.0, 1.5]}]}
img.attrs["ome"] = {"version": "0.5", "multiscales": [{"name": "image", "datasets": [dataset(0, 1), dataset(1, 2)],
    "axes": [{"name": n, "type": "space", "unit": "millimeter"} for n in "zyx"]}]}
nan = np.zeros((3, 3, 3), "float32")
nan[2, 1, 0] = np.nan
zarr.create_array(f"{d}/nan.zarr", shape=(3, 3, 3), dtype="float32")[:] = nan
print("OK")
"#;

/// The samples of `file` (raw little-endian `t`) as a volume with unit spacing.
fn raw_volume(file: &Path, dims: [usize; 3], t: ScalarType) -> Volume {
    let bytes = std::fs::read(file).unwrap();
    let header = VolumeHeader {
        dims,
        spacing: [1.0; 3],
        origin: [0.0; 3],
        scalar_type: t,
        value_scale: Default::default(),
        affine: None,
    };
    Volume::new(&header, VoxelData::from_bytes(t, &bytes, false)).unwrap()
}

/// A Zarr v3 array another tool wrote is refused as a store (naming the convert that makes one)
/// and converts, streamed, to a store that serves exactly the bricks of its samples, and to a
/// volume file; arrays sortfirst cannot read are refused with what is wrong.
#[test]
#[ignore = "needs python3 with zarr and numpy; .ci/run runs it (cargo test -- --ignored python_zarr)"]
fn python_zarr_array_converts_to_a_store() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [11usize, 7, 6];
    let result = Command::new("python3")
        .arg("-c")
        .arg(WRITE_PLAIN)
        .arg(dir.path())
        .args(dims.map(|d| d.to_string()))
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): install Python 3.11+ and run: {INSTALL}"));
    assert!(
        result.status.success(),
        "zarr-python could not write the arrays (needs: {INSTALL}):\n{}",
        String::from_utf8_lossy(&result.stderr)
    );
    for t in ScalarType::ALL {
        let plain = dir.path().join(format!("{}.zarr", t.name()));
        let vol = raw_volume(&dir.path().join(format!("{}.bin", t.name())), dims, t);
        let err = BrickStore::open(&plain).unwrap_err();
        assert!(matches!(&err, StoreError::Metadata { field, .. } if field == "sortfirst"), "{err}");
        assert!(err.to_string().contains("sortfirst convert"), "{err}");

        let out = dir.path().join(format!("{}-bricks.zarr", t.name()));
        let summary = convert(&plain, &out, 4, Codec::Zstd, &mut |_, _| {}).unwrap();
        assert_eq!(summary.header, vol.header(), "{t}");
        assert_store_matches(&BrickStore::open(&out).unwrap(), &vol, 4, &format!("plain {t}"));

        let file = dir.path().join(format!("{}.nrrd", t.name()));
        export(&plain, &file, &mut |_, _| {}).unwrap();
        assert!(formats::read_volume(&file).unwrap().data() == vol.data(), "{t}: exported samples differ");
    }
    let refused = |name: &str| {
        convert(&dir.path().join(name), &dir.path().join("refused.zarr"), 4, Codec::Zstd, &mut |_, _| {})
            .unwrap_err()
            .to_string()
    };
    for (name, needle) in [
        ("flat.zarr", "a 2-D array"),
        ("i32.zarr", "sortfirst reads uint8, uint16, int16, float32"),
        (
            "group.zarr",
            "a Zarr group, not an array nor an OME-Zarr image: give the path of one array inside it (its arrays: head)",
        ),
        ("nan.zarr", "sample (0, 1, 2) is NaN"),
    ] {
        let err = refused(name);
        assert!(err.contains(name) && err.contains(needle), "{name}: `{needle}` not in: {err}");
    }
    assert!(!dir.path().join("refused.zarr").exists());

    // The OME-Zarr image: refused as a store (no masks), converted from its finest level with
    // its scale and translation as spacing and origin (x first).
    let image = dir.path().join("image.ome.zarr");
    let err = BrickStore::open(&image).unwrap_err().to_string();
    assert!(err.contains("OME-Zarr image without sortfirst brick masks") && err.contains("sortfirst convert"), "{err}");
    let out = dir.path().join("image-bricks.zarr");
    let summary = convert(&image, &out, 4, Codec::Zstd, &mut |_, _| {}).unwrap();
    let vol = raw_volume(&dir.path().join("u16.bin"), dims, ScalarType::U16);
    let want = VolumeHeader { spacing: [0.5, 1.0, 2.0], origin: [1.5, -4.0, 10.0], ..vol.header() };
    assert_eq!(summary.header, want);
    let store = BrickStore::open(&out).unwrap();
    assert_eq!(store.header(), want);
    for b in 0..store.grid().n_bricks() {
        let (first, ext) = store.grid().stored(store.grid().coords(b));
        let got = store.read_brick(b).unwrap();
        let k = |x: usize, y: usize, z: usize| (first[0] + x) + dims[0] * ((first[1] + y) + dims[1] * (first[2] + z));
        let want: Vec<f32> = (0..ext.iter().product::<usize>())
            .map(|n| vol.data().get_f32(k(n % ext[0], n / ext[0] % ext[1], n / (ext[0] * ext[1]))))
            .collect();
        assert!((0..want.len()).all(|n| got.get_f32(n) == want[n]), "brick {b}");
    }
}

#[test]
#[ignore = "needs python3 with zarr and numpy; .ci/run runs it (cargo test -- --ignored python_zarr)"]
fn python_zarr_reads_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [7usize, 5, 4];
    let data: Vec<u16> = (0..dims.iter().product::<usize>()).map(|n| (n * 37 % 1000) as u16 + 5).collect();
    let vol = Volume::from_vec(dims, [1.0; 3], data.clone()).unwrap();
    assert_eq!(vol.scalar_type(), ScalarType::U16);
    let raw = dir.path().join("expected.u16");
    std::fs::write(&raw, data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
    // Every other store with an affine, so the checksum is recomputed with and without one.
    let affine = sortfirst_volume::Affine {
        linear: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [0.1, 2.0, -3.5],
    };
    for (n, codec) in Codec::ALL.into_iter().enumerate() {
        let out = dir.path().join(format!("tiny-{codec}.zarr"));
        let vol = vol.clone().with_affine((n % 2 == 1).then_some(affine)).unwrap();
        convert_volume(&vol, &out, 4, codec, &mut |_, _| {}).unwrap();
        let result = Command::new("python3")
            .arg("-c")
            .arg(SCRIPT)
            .arg(&out)
            .arg(&raw)
            .args(dims.map(|d| d.to_string()))
            .output()
            .unwrap_or_else(|e| panic!("cannot run python3 ({e}): install Python 3.11+ and run: {INSTALL}"));
        let stdout = String::from_utf8_lossy(&result.stdout);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(
            result.status.success() && stdout.contains("OK"),
            "zarr-python could not read the {codec} store (needs: {INSTALL}):\n{stdout}\n{stderr}"
        );
    }
}
