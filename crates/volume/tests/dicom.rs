//! DICOM series read as volumes: geometry from the patient coordinates (sorted along the
//! normal, whatever the file names and instance numbers say), values with their rescale, the
//! transfer syntaxes read, the choice among series, and the series refused with their reason.

mod dicom_writer;

use dicom_core::{DataElement, PrimitiveValue, VR};
use dicom_dictionary_std::tags;
use dicom_writer::{Series, Syntax};
use sortfirst_volume::formats::{self, Format, ReadOptions};
use sortfirst_volume::{ScalarType, ValueScale, VoxelData};
use std::path::Path;

const DIMS: [usize; 3] = [24, 20, 16];

fn f(i: usize, j: usize, k: usize) -> i16 {
    ((i * 37 + j * 101 + k * 517) % 3000) as i16 - 900
}

/// A coronal series with both in-plane axes flipped against LPS: columns run to the patient's
/// right, rows downwards (feet), slices towards anterior (RIA).
fn ct(uid: &str, number: i32) -> Series {
    Series::regular(uid, number, DIMS, [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.8, 0.6], [40.0, 12.5, 90.0], 2.5, f)
}

fn err(path: &Path, options: &ReadOptions) -> String {
    formats::read_volume_with(path, options).unwrap_err().to_string()
}

#[test]
fn ct_series_reads_sorted_by_position_with_scale_and_affine() {
    let dir = tempfile::tempdir().unwrap();
    let series = ct("1.2.826.0.1.3680043.2.1", 3);
    series.write(dir.path(), |_| Syntax::ExplicitLittle);
    std::fs::write(dir.path().join("notes.txt"), "not DICOM").unwrap();
    std::fs::copy(dir.path().read_dir().unwrap().next().unwrap().unwrap().path(), dir.path().join(".hidden")).unwrap();

    assert_eq!(Format::detect(dir.path()).unwrap(), Format::Dicom);
    let v = formats::read_volume(dir.path()).unwrap();
    assert_eq!(v.dims(), DIMS);
    assert_eq!(v.scalar_type(), ScalarType::I16);
    assert_eq!(v.spacing(), [0.6, 0.8, 2.5]);
    assert_eq!(v.origin(), [0.0; 3]);
    assert_eq!(v.value_scale(), ValueScale { slope: 2.0, inter: -1024.0 });
    let VoxelData::I16(samples) = v.data() else { panic!("not i16") };
    assert_eq!(samples, &series.samples);

    // LPS: column step -x·0.6, row step -z·0.8, slice step along the normal (0, -1, 0)·2.5 from
    // the first slice's position; RAS negates x and y.
    let a = v.affine().expect("an affine");
    let lps_linear = [[-0.6, 0.0, 0.0], [0.0, 0.0, -2.5], [0.0, -0.8, 0.0]];
    let lps_origin = [40.0, 12.5, 90.0];
    for r in 0..3 {
        let flip = if r < 2 { -1.0 } else { 1.0 };
        for (got, want) in a.linear[r].iter().zip(lps_linear[r]) {
            assert!((got - flip * want).abs() < 1e-6, "{a:?}");
        }
        assert!((a.translation[r] - flip * lps_origin[r]).abs() < 1e-9, "{a:?}");
    }
    assert_eq!(a.orientation().code, "RIA");

    let header = formats::read_header(dir.path()).unwrap();
    assert_eq!(header, v.header());
    assert_eq!(formats::time_points(dir.path()).unwrap(), 1);
    let listed = formats::dicom_series(dir.path()).unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!((listed[0].slices, listed[0].rows, listed[0].columns), (16, 20, 24));
    assert_eq!((listed[0].number, listed[0].modality.as_str()), (Some(3), "CT"));

    // One file: that slice alone, placed by its position.
    let one = dir
        .path()
        .read_dir()
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.starts_with(dir.path()) && p.file_name().unwrap().to_string_lossy().starts_with("IM"))
        .unwrap();
    assert_eq!(Format::detect(&one).unwrap(), Format::Dicom);
    let single = formats::read_volume(&one).unwrap();
    assert_eq!(single.dims(), [24, 20, 1]);
    assert!(err(dir.path(), &ReadOptions { time: Some(1), series: None }).contains("one volume"));
}

#[test]
fn every_supported_transfer_syntax_decodes_the_same_samples() {
    let dir = tempfile::tempdir().unwrap();
    let series = ct("1.2.3.77", 1);
    series.write(dir.path(), |k| Syntax::ALL[k % Syntax::ALL.len()]);
    let v = formats::read_volume(dir.path()).unwrap();
    let VoxelData::I16(samples) = v.data() else { panic!("not i16") };
    assert_eq!(samples, &series.samples);
}

#[test]
fn a_baseline_jpeg_slice_decodes_to_its_8_bit_samples() {
    let (columns, rows) = (24u16, 20u16);
    let grey: Vec<u8> = (0..rows as usize * columns as usize).map(|n| (n % 24 * 8 + n / 24 * 3) as u8).collect();
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, 100).encode(&grey, columns, rows, jpeg_encoder::ColorType::Luma).unwrap();
    if jpeg.len() % 2 == 1 {
        jpeg.push(0);
    }
    let mut obj = dicom_object::InMemDicomObject::new_empty();
    let mut put = |tag, vr, v: PrimitiveValue| {
        obj.put(DataElement::new(tag, vr, v));
    };
    put(tags::SOP_CLASS_UID, VR::UI, PrimitiveValue::from("1.2.840.10008.5.1.4.1.1.7"));
    put(tags::SOP_INSTANCE_UID, VR::UI, PrimitiveValue::from("1.2.3.60.1"));
    put(tags::SERIES_INSTANCE_UID, VR::UI, PrimitiveValue::from("1.2.3.60"));
    put(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16));
    put(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, PrimitiveValue::from("MONOCHROME2"));
    put(tags::ROWS, VR::US, PrimitiveValue::from(rows));
    put(tags::COLUMNS, VR::US, PrimitiveValue::from(columns));
    for tag in [tags::BITS_ALLOCATED, tags::BITS_STORED] {
        put(tag, VR::US, PrimitiveValue::from(8u16));
    }
    put(tags::HIGH_BIT, VR::US, PrimitiveValue::from(7u16));
    put(tags::PIXEL_REPRESENTATION, VR::US, PrimitiveValue::from(0u16));
    let fragments = dicom_core::value::PixelFragmentSequence::new(vec![], vec![jpeg]);
    obj.put(DataElement::new(tags::PIXEL_DATA, VR::OB, dicom_core::value::Value::PixelSequence(fragments)));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sc");
    dicom_writer::write_object(obj, &path, "1.2.840.10008.1.2.4.50");

    let v = formats::read_volume(&path).unwrap();
    assert_eq!((v.dims(), v.scalar_type(), v.affine()), ([24, 20, 1], ScalarType::U8, None));
    let VoxelData::U8(samples) = v.data() else { panic!("not u8") };
    // Lossy even at quality 100: a few levels off at most, in the right places.
    let worst = samples.iter().zip(&grey).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(worst <= 4, "{worst}");
}

#[test]
fn a_dicomdir_lists_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let series = ct("1.2.3.88", 4);
    let files = series.write(&dir.path().join("SER1"), |_| Syntax::ExplicitLittle);
    let names: Vec<String> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    let ids: Vec<[&str; 2]> = names.iter().map(|n| ["SER1", n.as_str()]).collect();
    let id_refs: Vec<&[&str]> = ids.iter().map(|p| &p[..]).collect();
    dicom_writer::write_dicomdir(&dir.path().join("DICOMDIR"), &id_refs);
    for input in [dir.path().join("DICOMDIR"), dir.path().to_path_buf()] {
        let v = formats::read_volume(&input).unwrap();
        let VoxelData::I16(samples) = v.data() else { panic!("not i16") };
        assert_eq!(samples, &series.samples, "{}", input.display());
    }
}

#[test]
fn several_series_need_a_choice_by_uid_or_number() {
    let dir = tempfile::tempdir().unwrap();
    let a = ct("1.2.3.10", 3);
    let mut b = Series::regular(
        "1.2.3.20",
        7,
        [8, 6, 5],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0],
        [0.0; 3],
        1.0,
        |i, j, k| (i + j + k) as i16,
    );
    b.description = "localiser".into();
    a.write(dir.path(), |_| Syntax::ExplicitLittle);
    b.write(dir.path(), |_| Syntax::ImplicitLittle);

    let message = err(dir.path(), &ReadOptions::default());
    for part in [
        "2 series",
        "1.2.3.10",
        "1.2.3.20",
        "series 3",
        "series 7",
        "localiser",
        "16 slices of 20×24",
        "5 slices of 6×8",
        "--series",
    ] {
        assert!(message.contains(part), "{part:?} missing from: {message}");
    }
    let pick = |s: &str| formats::read_volume_with(dir.path(), &ReadOptions { time: None, series: Some(s.into()) });
    assert_eq!(pick("1.2.3.10").unwrap().dims(), DIMS);
    assert_eq!(pick("3").unwrap().dims(), DIMS);
    assert_eq!(pick("7").unwrap().dims(), [8, 6, 5]);
    assert_eq!(
        formats::read_header_with(dir.path(), &ReadOptions { time: None, series: Some("1.2.3.20".into()) })
            .unwrap()
            .dims,
        [8, 6, 5]
    );
    let message = pick("9").unwrap_err().to_string();
    assert!(message.contains("no series") && message.contains("1.2.3.20"), "{message}");
    assert_eq!(
        formats::dicom_series(dir.path()).unwrap().iter().map(|s| s.number).collect::<Vec<_>>(),
        [Some(3), Some(7)]
    );
}

#[test]
fn gaps_tilts_sizes_duplicates_and_other_syntaxes_are_refused() {
    let refused = |series: &Series, expected: &[&str]| {
        let dir = tempfile::tempdir().unwrap();
        series.write(dir.path(), |_| Syntax::ExplicitLittle);
        let message = err(dir.path(), &ReadOptions::default());
        for part in expected {
            assert!(message.contains(part), "{part:?} missing from: {message}");
        }
    };
    let mut gap = ct("1.2.3.30", 1);
    gap.positions.remove(5);
    gap.samples.drain(5 * 480..6 * 480);
    refused(
        &gap,
        &[
            "ImagePositionPatient (0020,0032)",
            "irregular slice spacing",
            "-2.5000 mm to 2.5000 mm",
            "1 slice(s) missing",
        ],
    );

    let mut tilt = ct("1.2.3.31", 1);
    for (k, p) in tilt.positions.iter_mut().enumerate() {
        p[2] += 0.2 * k as f64;
    }
    refused(&tilt, &["gantry tilt of 4.57°", "ImagePositionPatient"]);

    let mut duplicate = ct("1.2.3.32", 1);
    duplicate.positions[9] = duplicate.positions[8];
    refused(&duplicate, &["the same slice position"]);

    let dir = tempfile::tempdir().unwrap();
    let sized = ct("1.2.3.33", 1);
    sized.write(dir.path(), |_| Syntax::ExplicitLittle);
    let mut other = Series::regular(
        "1.2.3.33",
        1,
        [24, 21, 1],
        [-1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0],
        [0.8, 0.6],
        [40.0, -40.0, 90.0],
        2.5,
        f,
    );
    other.slope = 2.0;
    other.write_slice(0, &dir.path().join("odd"), Syntax::ExplicitLittle);
    let message = err(dir.path(), &ReadOptions::default());
    assert!(message.contains("Rows/Columns") && message.contains("21×24") && message.contains("odd"), "{message}");

    let dir = tempfile::tempdir().unwrap();
    let mut turned = ct("1.2.3.34", 1);
    turned.write(dir.path(), |_| Syntax::ExplicitLittle);
    turned.row_cosines = [0.0, 1.0, 0.0];
    turned.write_slice(0, &dir.path().join("turned"), Syntax::ExplicitLittle);
    assert!(err(dir.path(), &ReadOptions::default()).contains("ImageOrientationPatient (0020,0037)"));

    // JPEG 2000 and a multi-frame file: refused naming the syntax or the tag.
    let dir = tempfile::tempdir().unwrap();
    let mut obj = dicom_object::InMemDicomObject::new_empty();
    obj.put(DataElement::new(tags::SOP_CLASS_UID, VR::UI, PrimitiveValue::from("1.2.840.10008.5.1.4.1.1.2")));
    obj.put(DataElement::new(tags::SOP_INSTANCE_UID, VR::UI, PrimitiveValue::from("1.2.3.40.1")));
    obj.put(DataElement::new(tags::ROWS, VR::US, PrimitiveValue::from(4u16)));
    dicom_writer::write_object(obj.clone(), &dir.path().join("j2k"), "1.2.840.10008.1.2.4.90");
    let message = err(&dir.path().join("j2k"), &ReadOptions::default());
    assert!(
        message.contains("JPEG 2000")
            && message.contains("1.2.840.10008.1.2.4.90")
            && message.contains("TransferSyntaxUID"),
        "{message}"
    );
    obj.put(DataElement::new(tags::NUMBER_OF_FRAMES, VR::IS, PrimitiveValue::from("3")));
    dicom_writer::write_object(obj, &dir.path().join("frames"), "1.2.840.10008.1.2.1");
    let message = err(&dir.path().join("frames"), &ReadOptions::default());
    assert!(message.contains("NumberOfFrames (0028,0008)") && message.contains("3 frames"), "{message}");

    // A directory without DICOM files.
    let empty = tempfile::tempdir().unwrap();
    assert!(err(empty.path(), &ReadOptions::default()).contains("no DICOM image files"));
}
