"""DICOM series read as pydicom reads them: pydicom's DICOMDIR test series (each readable one
equal to pydicom's pixel arrays sorted by position, the others refused with their reason), a
CT series written here from the MRI head (stored values, rescale and affine), and single files
in the compressed transfer syntaxes read (RLE, baseline JPEG) or refused (the others)."""

import io
import os
import random
import uuid

import numpy as np
import pytest
import sortfirst as sf

import pydicom  # the reference reader and writer: pip install pydicom
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.encaps import encapsulate
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, JPEGBaseline8Bit, RLELossless, generate_uid

TEST_FILES = os.path.join(os.path.dirname(pydicom.__file__), "data", "test_files")
DICOMDIR_TESTS = os.path.join(TEST_FILES, "dicomdirtests")


def series_of_dicomdir(path):
    """SeriesInstanceUID → [(file, dataset)] of the files a DICOMDIR references."""
    found = {}
    for record in pydicom.dcmread(path).DirectoryRecordSequence:
        if "ReferencedFileID" in record:
            file = os.path.join(os.path.dirname(path), *record.ReferencedFileID)
            ds = pydicom.dcmread(file)
            found.setdefault(ds.SeriesInstanceUID, []).append(ds)
    return found


def expected_volume(slices):
    """The (z, y, x) stored samples of a series sorted along its normal, or the reason it is
    refused: varying orientation, irregular slice steps."""
    iop = [np.array(ds.ImageOrientationPatient, float) for ds in slices] if "ImageOrientationPatient" in slices[0] else None
    if len(slices) == 1:
        return slices[0].pixel_array[np.newaxis], None
    if any(np.abs(o - iop[0]).max() > 1e-4 for o in iop):
        return None, "ImageOrientationPatient"
    normal = np.cross(iop[0][:3], iop[0][3:])
    along = [float(np.dot(np.array(ds.ImagePositionPatient, float), normal)) for ds in slices]
    order = np.argsort(along)
    steps = np.diff(np.array(along)[order])
    if np.abs(steps - np.median(steps)).max() > 0.01 * np.median(steps):
        return None, "irregular slice spacing"
    return np.stack([slices[i].pixel_array for i in order]), None


def test_dicomdir_series_equal_pydicom_sorted_by_position():
    dicomdir = os.path.join(DICOMDIR_TESTS, "DICOMDIR")
    found = series_of_dicomdir(dicomdir)
    assert len(found) >= 8
    read = refused = 0
    for uid, slices in found.items():
        expected, reason = expected_volume(slices)
        for path in (dicomdir, DICOMDIR_TESTS):
            if reason is None:
                vol = sf.open(path, series=uid)
                assert np.array_equal(vol.to_numpy(), expected), uid
                slope = float(slices[0].get("RescaleSlope", 1))
                assert vol.value_scale == pytest.approx((slope, float(slices[0].get("RescaleIntercept", 0))))
                read += 1
            else:
                with pytest.raises(ValueError, match=reason):
                    sf.open(path, series=uid)
                refused += 1
    assert read >= 6 and refused >= 4, (read, refused)
    # Without a choice: every series listed; series numbers shared by several series need the UID.
    with pytest.raises(ValueError) as e:
        sf.open(dicomdir)
    assert all(uid in str(e.value) for uid in found)
    with pytest.raises(ValueError, match="pick one by UID"):
        sf.open(dicomdir, series="1")
    assert sf.time_points(dicomdir, series=next(iter(found))) == 1


def ct_slice(stored, position, spacing, uid, number, syntax=ExplicitVRLittleEndian):
    """A CT slice dataset of int16 `stored` (rows, columns) at LPS `position`, axial with both
    in-plane axes pointing to the patient's right and anterior (against LPS)."""
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = CTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
    ds.Modality, ds.SeriesInstanceUID, ds.SeriesNumber = "CT", uid, 5
    ds.InstanceNumber = number
    ds.ImageOrientationPatient = [-1, 0, 0, 0, -1, 0]
    ds.ImagePositionPatient = [float(v) for v in position]
    ds.PixelSpacing = [spacing[1], spacing[0]]
    ds.SliceThickness = 3.0
    ds.Rows, ds.Columns = stored.shape
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
    ds.RescaleSlope, ds.RescaleIntercept = 2, -1024
    ds.PixelData = stored.astype("<i2").tobytes()
    if syntax != ExplicitVRLittleEndian:
        ds.compress(syntax)
    return ds


def test_head_written_as_ct_series_reads_sample_for_sample(tmp_path):
    data = os.environ.get("SORTFIRST_TEST_DATA")
    if not data:
        pytest.skip("SORTFIRST_TEST_DATA is unset (CI sets it to the directory of mni152_t1_1mm.nii.gz)")
    nib = pytest.importorskip("nibabel")
    img = nib.load(os.path.join(data, "mni152_t1_1mm.nii.gz"))
    head = np.asanyarray(img.dataobj).astype(np.int16)  # (x, y, z)
    affine = img.affine
    spacing = np.linalg.norm(affine[:3, :3], axis=0)
    # The head's RAS affine is axis-aligned, i and j along +x and +y: in LPS, -x and -y.
    assert np.allclose(affine[:3, :3], np.diag(spacing))
    uid = generate_uid()
    slices = list(range(head.shape[2]))
    random.Random(7).shuffle(slices)
    for n, k in enumerate(slices):
        ras = affine @ np.array([0, 0, k, 1.0])
        lps = [-ras[0], -ras[1], ras[2]]
        syntax = RLELossless if k % 10 == 3 else ExplicitVRLittleEndian
        ds = ct_slice(head[:, :, k].T, lps, spacing, uid, n + 1, syntax)
        ds.save_as(tmp_path / uuid.uuid4().hex, enforce_file_format=True)

    vol = sf.open(tmp_path)
    assert vol.dims == head.shape and vol.dtype == "i16"
    assert np.array_equal(vol.to_numpy(), head.transpose(2, 1, 0))
    assert vol.value_scale == (2.0, -1024.0)
    assert vol.spacing == pytest.approx(tuple(spacing))
    assert np.allclose(np.array(vol.affine), affine, atol=1e-5)
    data_units = vol.to_numpy().astype(float) * 2 - 1024
    assert data_units.min() == 2 * head.min() - 1024


def test_single_files_rle_and_baseline_jpeg_read_the_other_syntaxes_refused(tmp_path):
    for name in ("MR_small.dcm", "MR_small_RLE.dcm", "MR_small_bigendian.dcm", "MR_small_implicit.dcm", "CT_small.dcm"):
        path = os.path.join(TEST_FILES, name)
        vol = sf.open(path)
        assert np.array_equal(vol.to_numpy()[0], pydicom.dcmread(path).pixel_array), name

    # No monochrome 8-bit baseline JPEG ships with pydicom: encode one with pillow.
    Image = pytest.importorskip("PIL.Image")
    grey = (np.add.outer(np.arange(48), np.arange(64)) * 2 % 256).astype(np.uint8)
    jpeg = io.BytesIO()
    Image.fromarray(grey).save(jpeg, format="JPEG", quality=90)
    ds = pydicom.dcmread(os.path.join(TEST_FILES, "MR_small.dcm"))
    ds.file_meta.TransferSyntaxUID = JPEGBaseline8Bit
    ds.Rows, ds.Columns = grey.shape
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
    ds.PixelData = encapsulate([jpeg.getvalue()])
    ds["PixelData"].VR = "OB"
    ds.save_as(tmp_path / "jpeg.dcm", enforce_file_format=True)
    ours = sf.open(tmp_path / "jpeg.dcm").to_numpy()[0].astype(int)
    theirs = pydicom.dcmread(tmp_path / "jpeg.dcm").pixel_array.astype(int)
    # Two JPEG decoders (jpeg-decoder, libjpeg) may round the inverse DCT differently.
    assert ours.shape == theirs.shape and np.abs(ours - theirs).max() <= 1

    refused = {
        "JPEG-lossy.dcm": ["JPEG Extended", "1.2.840.10008.1.2.4.51", "TransferSyntaxUID"],
        "JPEG2000.dcm": ["JPEG 2000", "1.2.840.10008.1.2.4.91"],
        "SC_rgb_jpeg_gdcm.dcm": ["JPEG Lossless", "1.2.840.10008.1.2.4.70"],
        "SC_rgb_jpeg_dcmtk.dcm": ["SamplesPerPixel (0028,0002)", "3 samples per pixel"],
        "rtdose_rle_1frame.dcm": ["BitsAllocated (0028,0100)", "32 bits"],
        "SC_rgb_rle_2frame.dcm": ["NumberOfFrames (0028,0008)", "2 frames"],
    }
    for name, parts in refused.items():
        with pytest.raises(ValueError) as e:
            sf.open(os.path.join(TEST_FILES, name))
        for part in parts:
            assert part in str(e.value), (name, str(e.value))
