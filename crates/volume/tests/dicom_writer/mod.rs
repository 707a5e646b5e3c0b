//! Writes DICOM slice series for tests (the volume crate's and the command line's): one file
//! per slice, in any of the transfer syntaxes the reader supports, under names that say nothing
//! of the slice order.

use dicom_core::value::{DataSetSequence, PixelFragmentSequence, Value};
use dicom_core::{DataElement, PrimitiveValue, Tag, VR};
use dicom_dictionary_std::tags;
use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
use std::path::{Path, PathBuf};

/// How a slice's pixel data is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Syntax {
    ExplicitLittle,
    ImplicitLittle,
    ExplicitBig,
    Rle,
}

impl Syntax {
    pub const ALL: [Syntax; 4] = [Syntax::ExplicitLittle, Syntax::ImplicitLittle, Syntax::ExplicitBig, Syntax::Rle];

    fn uid(self) -> &'static str {
        match self {
            Syntax::ExplicitLittle => "1.2.840.10008.1.2.1",
            Syntax::ImplicitLittle => "1.2.840.10008.1.2",
            Syntax::ExplicitBig => "1.2.840.10008.1.2.2",
            Syntax::Rle => "1.2.840.10008.1.2.5",
        }
    }
}

/// A CT series of signed 16-bit slices: `samples` holds slice after slice (in volume order,
/// column fastest), slice `k` at `positions[k]`.
#[derive(Clone, Debug)]
pub struct Series {
    pub uid: String,
    pub number: i32,
    pub description: String,
    pub rows: usize,
    pub columns: usize,
    /// `ImageOrientationPatient`: the direction of increasing column, then of increasing row (LPS).
    pub row_cosines: [f64; 3],
    pub column_cosines: [f64; 3],
    /// `PixelSpacing`: between rows, between columns.
    pub pixel_spacing: [f64; 2],
    pub positions: Vec<[f64; 3]>,
    pub slope: f64,
    pub intercept: f64,
    pub samples: Vec<i16>,
}

impl Series {
    /// `n` slices `spacing` apart along the normal from `first`, samples `f(i, j, k)`.
    #[allow(clippy::too_many_arguments)]
    pub fn regular(
        uid: &str,
        number: i32,
        [columns, rows, n]: [usize; 3],
        row_cosines: [f64; 3],
        column_cosines: [f64; 3],
        pixel_spacing: [f64; 2],
        first: [f64; 3],
        spacing: f64,
        f: impl Fn(usize, usize, usize) -> i16,
    ) -> Self {
        let normal = cross(row_cosines, column_cosines);
        let positions = (0..n).map(|k| std::array::from_fn(|r| first[r] + k as f64 * spacing * normal[r])).collect();
        let mut samples = Vec::with_capacity(columns * rows * n);
        for k in 0..n {
            for j in 0..rows {
                for i in 0..columns {
                    samples.push(f(i, j, k));
                }
            }
        }
        Series {
            uid: uid.into(),
            number,
            description: format!("test series {number}"),
            rows,
            columns,
            row_cosines,
            column_cosines,
            pixel_spacing,
            positions,
            slope: 2.0,
            intercept: -1024.0,
            samples,
        }
    }

    /// Writes slice `k` to `path` in `syntax`.
    pub fn write_slice(&self, k: usize, path: &Path, syntax: Syntax) {
        let plane = self.rows * self.columns;
        let slice = &self.samples[k * plane..(k + 1) * plane];
        let ds = |v: &[f64]| PrimitiveValue::Strs(v.iter().map(|x| format!("{x}")).collect());
        let text = |s: &str| PrimitiveValue::from(s.to_string());
        let sop = format!("{}.{}", self.uid, k + 1);
        let mut obj = InMemDicomObject::new_empty();
        let mut put = |tag: Tag, vr: VR, v: PrimitiveValue| {
            obj.put(DataElement::new(tag, vr, v));
        };
        put(tags::SOP_CLASS_UID, VR::UI, text("1.2.840.10008.5.1.4.1.1.2"));
        put(tags::SOP_INSTANCE_UID, VR::UI, text(&sop));
        put(tags::MODALITY, VR::CS, text("CT"));
        put(tags::SERIES_INSTANCE_UID, VR::UI, text(&self.uid));
        put(tags::SERIES_NUMBER, VR::IS, text(&self.number.to_string()));
        put(tags::SERIES_DESCRIPTION, VR::LO, text(&self.description));
        // Deliberately not the slice order: the reader must sort by position.
        put(tags::INSTANCE_NUMBER, VR::IS, text(&(self.positions.len() - k).to_string()));
        let orientation: Vec<f64> = self.row_cosines.iter().chain(&self.column_cosines).copied().collect();
        put(tags::IMAGE_ORIENTATION_PATIENT, VR::DS, ds(&orientation));
        put(tags::IMAGE_POSITION_PATIENT, VR::DS, ds(&self.positions[k]));
        put(tags::PIXEL_SPACING, VR::DS, ds(&self.pixel_spacing));
        put(tags::SLICE_THICKNESS, VR::DS, ds(&[9.0]));
        put(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16));
        put(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, text("MONOCHROME2"));
        put(tags::ROWS, VR::US, PrimitiveValue::from(self.rows as u16));
        put(tags::COLUMNS, VR::US, PrimitiveValue::from(self.columns as u16));
        put(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16));
        put(tags::BITS_STORED, VR::US, PrimitiveValue::from(16u16));
        put(tags::HIGH_BIT, VR::US, PrimitiveValue::from(15u16));
        put(tags::PIXEL_REPRESENTATION, VR::US, PrimitiveValue::from(1u16));
        put(tags::RESCALE_SLOPE, VR::DS, ds(&[self.slope]));
        put(tags::RESCALE_INTERCEPT, VR::DS, ds(&[self.intercept]));
        let words: Vec<u16> = slice.iter().map(|&v| v as u16).collect();
        match syntax {
            Syntax::Rle => {
                let fragment = rle_encode(&words);
                obj.put(DataElement::new(
                    tags::PIXEL_DATA,
                    VR::OB,
                    Value::PixelSequence(PixelFragmentSequence::new(vec![], vec![fragment])),
                ));
            }
            _ => put(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(words.into())),
        }
        write_object(obj, path, syntax.uid());
    }

    /// Writes every slice into `dir`, slice `k` in `syntax(k)`, under names unrelated to the
    /// order (and none ending `.dcm`); returns the paths, in slice order.
    pub fn write(&self, dir: &Path, syntax: impl Fn(usize) -> Syntax) -> Vec<PathBuf> {
        std::fs::create_dir_all(dir).unwrap();
        (0..self.positions.len())
            .map(|k| {
                let path = dir.join(scrambled_name(&self.uid, k));
                self.write_slice(k, &path, syntax(k));
                path
            })
            .collect()
    }
}

/// Writes `obj` with a file meta group of transfer syntax `syntax`.
pub fn write_object(obj: InMemDicomObject, path: &Path, syntax: &str) {
    let meta = FileMetaTableBuilder::new().transfer_syntax(syntax);
    obj.with_meta(meta).unwrap().write_to_file(path).unwrap();
}

/// Writes a DICOMDIR at `path` referencing `files` (relative paths below its directory).
pub fn write_dicomdir(path: &Path, files: &[&[&str]]) {
    let records: Vec<InMemDicomObject> = files
        .iter()
        .map(|parts| {
            let mut record = InMemDicomObject::new_empty();
            record.put(DataElement::new(tags::DIRECTORY_RECORD_TYPE, VR::CS, PrimitiveValue::from("IMAGE")));
            let id = PrimitiveValue::Strs(parts.iter().map(|p| p.to_string()).collect());
            record.put(DataElement::new(tags::REFERENCED_FILE_ID, VR::CS, id));
            record
        })
        .collect();
    let mut obj = InMemDicomObject::new_empty();
    obj.put(DataElement::new(tags::SOP_CLASS_UID, VR::UI, PrimitiveValue::from("1.2.840.10008.1.3.10")));
    obj.put(DataElement::new(tags::SOP_INSTANCE_UID, VR::UI, PrimitiveValue::from("1.2.3.4.99")));
    obj.put(DataElement::new(tags::DIRECTORY_RECORD_SEQUENCE, VR::SQ, Value::Sequence(DataSetSequence::from(records))));
    write_object(obj, path, "1.2.840.10008.1.2.1");
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// A name from a hash of the series and slice: the directory's name order is not the slices'.
fn scrambled_name(uid: &str, k: usize) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in uid.bytes().chain(k.to_le_bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("IM{h:016x}")
}

/// RLE Lossless (PS3.5 annex G) of 16-bit samples: two segments (high bytes, low bytes), each
/// as literal runs of at most 128 bytes, padded to even length with a no-op run header.
fn rle_encode(words: &[u16]) -> Vec<u8> {
    let planes = [words.iter().map(|w| (w >> 8) as u8).collect::<Vec<u8>>(), words.iter().map(|&w| w as u8).collect()];
    let segments: Vec<Vec<u8>> = planes
        .iter()
        .map(|plane| {
            let mut seg = Vec::new();
            for run in plane.chunks(128) {
                seg.push((run.len() - 1) as u8);
                seg.extend_from_slice(run);
            }
            if seg.len() % 2 == 1 {
                seg.push(0x80);
            }
            seg
        })
        .collect();
    let mut out = Vec::new();
    let mut header = [0u32; 16];
    header[0] = segments.len() as u32;
    let mut offset = 64u32;
    for (n, seg) in segments.iter().enumerate() {
        header[n + 1] = offset;
        offset += seg.len() as u32;
    }
    for v in header {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for seg in &segments {
        out.extend_from_slice(seg);
    }
    out
}
