"""Every NIfTI-1/2 and Analyze file of nibabel's test data (and the pairs nibabel writes) read
as nibabel reads it: dims, spacing, stored values, scaling, the affine; the rest refused
clearly."""

import glob
import os

import numpy as np
import pytest
import sortfirst as sf

import nibabel as nib  # the reference reader: pip install nibabel
DATA = os.path.join(os.path.dirname(nib.__file__), "tests", "data")
KINDS = (nib.Nifti1Image, nib.Nifti2Image, nib.Nifti1Pair, nib.Nifti2Pair, nib.AnalyzeImage)


def check_same(ours: sf.Volume, img, t=None):
    stored = np.asanyarray(img.dataobj.get_unscaled())
    if stored.ndim == 4:
        stored = stored[..., t]
    stored = stored.reshape(stored.shape[:3])
    if stored.dtype.kind == "f" and not np.isfinite(stored).all():
        # docs/conventions.md: NaN and -Inf become the smallest finite value, +Inf the largest.
        finite = stored[np.isfinite(stored)]
        lo, hi = (finite.min(), finite.max()) if finite.size else (0, 0)
        stored = np.where(np.isnan(stored) | (stored == -np.inf), lo, np.where(stored == np.inf, hi, stored))
    assert ours.dims == stored.shape
    assert np.array_equal(ours.to_numpy(), stored.transpose(2, 1, 0)), "stored values"
    assert ours.spacing == pytest.approx(tuple(float(z) for z in img.header.get_zooms()[:3]))
    # nibabel moves the scaling into the image's data proxy on load.
    assert ours.value_scale == pytest.approx((float(img.dataobj.slope), float(img.dataobj.inter)))
    check_affine(ours, img.affine)


def check_affine(ours: sf.Volume, affine):
    """Our affine is nibabel's: both computed in float64 from the header's float32 (NIfTI-1) or
    float64 (NIfTI-2) fields, by the same formulas; nibabel computes the qform's quaternion `a`
    in long double, so the two may differ in the last bits (1e-5 relative, well above them)."""
    got = ours.affine
    assert got.shape == (4, 4) and got.dtype == np.float64
    scale = np.abs(affine).max()
    np.testing.assert_allclose(got, affine, rtol=1e-5, atol=1e-5 * scale)


def test_nibabel_test_files():
    files = sorted(glob.glob(os.path.join(DATA, "*.nii")) + glob.glob(os.path.join(DATA, "*.nii.gz")) + glob.glob(os.path.join(DATA, "*.hdr")))
    assert len(files) >= 8, files
    checked = refused = 0
    for f in files:
        img = nib.load(f)
        readable = isinstance(img, KINDS) and len(img.shape) in (3, 4) and os.path.exists(img.get_filename().replace(".hdr", ".img")) if f.endswith(".hdr") else isinstance(img, KINDS) and len(img.shape) in (3, 4)
        try:
            n = sf.time_points(f)
        except (ValueError, OSError) as e:
            assert not readable, f"{f}: {e}"
            refused += 1
            continue
        if not readable or img.get_data_dtype().newbyteorder("=") not in (np.uint8, np.uint16, np.int16, np.float32):
            with pytest.raises((ValueError, OSError)) as e:
                sf.open(f, time=0)
            assert os.path.basename(f) in str(e.value) or ".img" in str(e.value), str(e.value)
            refused += 1
            continue
        series = img.shape[3] if len(img.shape) == 4 else 1
        assert n == series, f
        if series > 1:
            with pytest.raises(ValueError, match=f"a 4-D series of {series} volumes"):
                sf.open(f)
        for t in range(series):
            check_same(sf.open(f, time=t if series > 1 else None), img, t)
        checked += 1
    assert checked >= 6 and refused >= 1, (checked, refused)


NIFTI = [(nib.Nifti1Pair, ".img"), (nib.Nifti2Pair, ".hdr"), (nib.Nifti2Image, ".nii.gz")]
ANALYZE = [(nib.AnalyzeImage, ".img"), (nib.AnalyzeImage, ".hdr")]
ALL_TYPES = [np.uint8, np.int16, np.uint16, np.float32]
# Analyze 7.5 has no uint16.
CASES = [(k, e, t) for k, e in NIFTI for t in ALL_TYPES] + [(k, e, t) for k, e in ANALYZE for t in ALL_TYPES if t != np.uint16]


@pytest.mark.parametrize("kind, ext, dtype", CASES)
def test_files_nibabel_writes(tmp_path, kind, ext, dtype):
    rng = np.random.default_rng(3)
    data = rng.integers(0, 200, (7, 6, 5, 3)).astype(dtype)
    img = kind(data, np.diag([0.5, 1.5, 2.0, 1.0]))
    if hasattr(img.header, "set_slope_inter") and kind is not nib.AnalyzeImage:
        img.header.set_slope_inter(2.0, -7.0)
    path = str(tmp_path / f"v{ext}")
    nib.save(img, path)
    back = nib.load(path)
    assert sf.time_points(path) == 3
    for t in range(3):
        check_same(sf.open(path, time=t), back, t)
    with pytest.raises(ValueError, match="time 3|volume 3 asked for"):
        sf.open(path, time=3)


def test_a_series_renders_each_volume(tmp_path):
    z, y, x = np.meshgrid(*[np.linspace(-1, 1, 24)] * 3, indexing="ij")
    frames = [(200 * np.exp(-4 * ((x - 0.3 * t) ** 2 + y**2 + z**2))).astype(np.uint8) for t in range(3)]
    path = str(tmp_path / "moving.nii.gz")
    nib.save(nib.Nifti1Image(np.stack([f.transpose(2, 1, 0) for f in frames], axis=-1), np.eye(4)), path)
    images = [sf.Renderer(sf.open(path, time=t)).render(size=(40, 40)) for t in range(3)]
    for t, im in enumerate(images):
        assert np.array_equal(im, sf.Renderer(sf.Volume(frames[t])).render(size=(40, 40)))
    assert not np.array_equal(images[0], images[2])


def oblique_affine():
    """Rotated about two axes, mirrored in z, with the spacing (0.5, 1.5, 2) as axis lengths."""
    c, s = np.cos(0.4), np.sin(0.4)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    a = np.eye(4)
    a[:3, :3] = rz @ rx @ np.diag([0.5, 1.5, -2.0])
    a[:3, 3] = [-30.5, 12.25, 7.0]
    return a


@pytest.mark.parametrize("xform", ["sform", "qform", "both", "neither"])
def test_affines_nibabel_writes(tmp_path, xform):
    data = np.arange(7 * 6 * 5, dtype=np.int16).reshape(7, 6, 5)
    img = nib.Nifti1Image(data, None)
    affine = oblique_affine()
    if xform in ("sform", "both"):
        img.header.set_sform(affine, code=1)
    if xform in ("qform", "both"):
        img.header.set_qform(affine @ np.diag([1.0, 1.0, 1.0, 1.0]), code=1)
    if xform == "neither":
        img.header.set_sform(None, code=0)
        img.header.set_qform(None, code=0)
    img.header.set_zooms((0.5, 1.5, 2.0))
    path = str(tmp_path / f"{xform}.nii")
    nib.save(img, path)
    back = nib.load(path)
    if xform != "neither":
        np.testing.assert_allclose(back.affine, affine, atol=1e-5)
    check_affine(sf.open(path), back.affine)


def test_affine_given_to_a_volume_and_written(tmp_path):
    data = np.arange(7 * 6 * 5, dtype=np.uint16).reshape(7, 6, 5)  # (x, y, z) as nibabel's
    affine = oblique_affine()
    vol = sf.Volume(data, spacing=(0.5, 1.5, 2.0), axes="xyz", affine=affine)
    np.testing.assert_array_equal(vol.affine, affine)
    # The index is (x, y, z) whatever the axes: the same volume from the (z, y, x) array.
    zyx = sf.Volume(np.ascontiguousarray(data.transpose(2, 1, 0)), spacing=(2.0, 1.5, 0.5), affine=affine)
    np.testing.assert_array_equal(zyx.affine, affine)
    assert zyx.dims == vol.dims == (7, 6, 5)
    # Without one: the grid's.
    plain = sf.Volume(data, spacing=(0.5, 1.5, 2.0), origin=(1.0, 2.0, 3.0), axes="xyz")
    np.testing.assert_array_equal(plain.affine, [[0.5, 0, 0, 1], [0, 1.5, 0, 2], [0, 0, 2, 3], [0, 0, 0, 1]])
    for bad, match in [(np.eye(3), "4x4"), (np.zeros((4, 4)), "4x4"), (np.diag([1.0, 0.0, 1.0, 1.0]), "singular")]:
        with pytest.raises(ValueError, match=match):
            sf.Volume(data, axes="xyz", affine=bad)
    # A file read with nibabel and ours agree on where the volume lies.
    path = str(tmp_path / "oblique.nii.gz")
    nib.save(nib.Nifti1Image(data, affine), path)
    check_affine(sf.open(path), nib.load(path).affine)


@pytest.mark.parametrize("origin", [(3, 4, 5), (0, 0, 0), (30, 4, 5)])
def test_analyze_spm_origin(tmp_path, origin):
    """nibabel loads Analyze 7.5 as SPM Analyze: its affine is centred on SPM's 1-based
    `origin` when that is set and within the volume's reach, else on the volume's centre."""
    data = np.arange(7 * 6 * 5, dtype=np.int16).reshape(7, 6, 5)
    hdr = nib.Spm2AnalyzeHeader()
    hdr.set_data_shape(data.shape)
    hdr.set_data_dtype(np.int16)
    hdr.set_zooms((2.0, 3.0, 4.0))
    hdr["origin"][:3] = origin
    path = tmp_path / "spm.hdr"
    path.write_bytes(hdr.binaryblock)
    (tmp_path / "spm.img").write_bytes(data.tobytes(order="F"))
    img = nib.load(str(path))
    assert isinstance(img, nib.Spm2AnalyzeImage)
    check_affine(sf.open(str(path)), img.affine)
