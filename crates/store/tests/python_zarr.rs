//! The store is plain Zarr v3: zarr-python reads the samples back (array[k, j, i] == sample
//! (i, j, k)) and the sortfirst attributes, for every codec.
//!
//! Needs python3 with zarr >= 3 (`pip install "zarr>=3"`); the test fails, not skips, without
//! it, so CI cannot pass while the store is unreadable by other tools.

use sortfirst_store::{convert_volume, Codec};
use sortfirst_volume::{ScalarType, Volume};
use std::process::Command;

const INSTALL: &str = r#"pip install "zarr>=3""#;

const SCRIPT: &str = r#"
import json, sys
try:
    import numpy as np
    import zarr
except ImportError as e:
    sys.exit(f"cannot import zarr ({e}): run: pip install \"zarr>=3\"")
if int(zarr.__version__.split(".")[0]) < 3:
    sys.exit(f"zarr {zarr.__version__} reads no Zarr v3: run: pip install \"zarr>=3\"")
store, raw, nx, ny, nz = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
a = zarr.open(store, mode="r")
assert a.shape == (nz, ny, nx), a.shape
assert a.dtype == np.uint16, a.dtype
want = np.fromfile(raw, dtype="<u2").reshape(nz, ny, nx)
got = a[:]
assert (got == want).all(), "samples differ"
assert got[2, 1, 3] == want.ravel()[3 + nx * (1 + ny * 2)]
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
    return bytes(out)
want_sum = "sha256:" + hashlib.sha256(canonical(meta)).hexdigest()
assert meta["checksum"] == want_sum, (meta["checksum"], want_sum)
print("zarr", zarr.__version__, "OK")
"#;

#[test]
fn zarr_python_reads_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [7usize, 5, 4];
    let data: Vec<u16> = (0..dims.iter().product::<usize>()).map(|n| (n * 37 % 1000) as u16 + 5).collect();
    let vol = Volume::from_vec(dims, [1.0; 3], data.clone()).unwrap();
    assert_eq!(vol.scalar_type(), ScalarType::U16);
    let raw = dir.path().join("expected.u16");
    std::fs::write(&raw, data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
    for codec in Codec::ALL {
        let out = dir.path().join(format!("tiny-{codec}.zarr"));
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
