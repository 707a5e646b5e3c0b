//! Writing any format: the one [`SlabWriter`] all formats share, over [`crate::output`]'s files
//! (a temporary renamed into place, or a FIFO or device written in place).
//!
//! A format's writer only describes its file layout as a [`StreamSpec`] (header bytes before
//! the samples, compression, byte order, a companion file such as a sidecar or a detached
//! header); [`StreamWriter`] streams the slabs, counts the samples and commits the files.

use super::{Compression, SlabWriter};
use crate::error::VolumeError;
use crate::output::OutputFile;
use crate::scalar::{Scalar, VoxelData};
use crate::volume::VolumeHeader;
use crate::with_voxels;
use flate2::write::{GzEncoder, ZlibEncoder};
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::PathBuf;

/// Something written when the samples are complete, knowing the stored size of the data.
pub(crate) enum Extra {
    /// Overwrite bytes of the data file at `offset` (a size field in an attached header).
    Patch { offset: u64, bytes: Vec<u8> },
    /// The content of the spec's companion file, committed after the data file so that it
    /// never names missing data.
    Companion(Vec<u8>),
}

/// Called at `finish` with the bytes stored after the plain prefix (the compressed size when
/// compressing).
pub(crate) type Epilogue = Box<dyn FnOnce(u64) -> Vec<Extra>>;

/// A format's file layout, as a [`StreamWriter`] writes it.
pub(crate) struct StreamSpec {
    /// The file holding the samples.
    pub data_path: PathBuf,
    /// A second file (a sidecar or a detached header) whose content the epilogue gives.
    pub companion: Option<PathBuf>,
    /// Whether the epilogue patches the data file (which must then be seekable).
    pub patches: bool,
    /// Bytes written as they are before the samples (an attached text header).
    pub plain_prefix: Vec<u8>,
    /// Bytes written through the compressor before the samples (the NIfTI header of a
    /// `.nii.gz`, which compresses the whole file).
    pub encoded_prefix: Vec<u8>,
    pub compression: Compression,
    pub big_endian: bool,
    pub epilogue: Epilogue,
}

/// Counts the bytes that pass through to the file.
struct Counter<W> {
    inner: W,
    count: u64,
}

impl<W: Write> Write for Counter<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.count += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

type FileOut = Counter<BufWriter<OutputFile>>;

/// The data file, through the chosen compressor.
enum Sink {
    Plain(FileOut),
    Gzip(GzEncoder<FileOut>),
    Zlib(ZlibEncoder<FileOut>),
}

impl Sink {
    fn writer(&mut self) -> &mut dyn Write {
        match self {
            Sink::Plain(w) => w,
            Sink::Gzip(w) => w,
            Sink::Zlib(w) => w,
        }
    }

    /// Ends the compressed stream and returns the file writer.
    fn finish(self) -> io::Result<FileOut> {
        match self {
            Sink::Plain(w) => Ok(w),
            Sink::Gzip(w) => w.finish(),
            Sink::Zlib(w) => w.finish(),
        }
    }
}

/// The [`SlabWriter`] of every format.
pub(crate) struct StreamWriter {
    sink: Sink,
    data_path: PathBuf,
    companion: Option<PathBuf>,
    header: VolumeHeader,
    big_endian: bool,
    epilogue: Epilogue,
    written: u64,
    failed: bool,
    buf: Vec<u8>,
}

/// Samples encoded at a time.
const CHUNK_SAMPLES: usize = 64 << 10;

impl StreamWriter {
    /// Creates the temporary data file and writes the prefixes.
    pub fn create(spec: StreamSpec, header: &VolumeHeader) -> Result<Self, VolumeError> {
        let out = OutputFile::create(&spec.data_path)?;
        let path = spec.data_path.clone();
        if spec.patches && !out.is_seekable() {
            return Err(VolumeError::Output {
                path,
                message: "this layout writes a size into its header after the samples, which a pipe or device \
                          cannot take; write a regular file (or a detached header, .mhd)"
                    .into(),
            });
        }
        let mut file = BufWriter::new(out);
        file.write_all(&spec.plain_prefix).map_err(|e| VolumeError::io(&path, e))?;
        let out = Counter { inner: file, count: 0 };
        let level = flate2::Compression::default();
        let mut sink = match spec.compression {
            Compression::None => Sink::Plain(out),
            Compression::Gzip => Sink::Gzip(GzEncoder::new(out, level)),
            Compression::Zlib => Sink::Zlib(ZlibEncoder::new(out, level)),
        };
        sink.writer().write_all(&spec.encoded_prefix).map_err(|e| VolumeError::io(&path, e))?;
        Ok(Self {
            sink,
            data_path: path,
            companion: spec.companion,
            header: header.clone(),
            big_endian: spec.big_endian,
            epilogue: spec.epilogue,
            written: 0,
            failed: false,
            buf: Vec::new(),
        })
    }

    fn invalid(&self, message: String) -> VolumeError {
        VolumeError::Invalid(format!("{}: {message}", self.data_path.display()))
    }

    fn put<T: Scalar>(&mut self, samples: &[T]) -> io::Result<()> {
        for chunk in samples.chunks(CHUNK_SAMPLES) {
            self.buf.clear();
            for &x in chunk {
                x.write_bytes(&mut self.buf, self.big_endian);
            }
            self.sink.writer().write_all(&self.buf)?;
        }
        Ok(())
    }
}

impl SlabWriter for StreamWriter {
    fn write_slab(&mut self, data: &VoxelData) -> Result<(), VolumeError> {
        if self.failed {
            return Err(self.invalid("an earlier write failed; the file is abandoned".into()));
        }
        if data.scalar_type() != self.header.scalar_type {
            return Err(self.invalid(format!(
                "slab holds {} samples but the header says {}",
                data.scalar_type(),
                self.header.scalar_type
            )));
        }
        let plane = (self.header.dims[0] * self.header.dims[1]) as u64;
        let len = data.len() as u64;
        if len / plane * plane != len {
            return Err(self.invalid(format!(
                "slab of {len} samples is not a whole number of {}x{} z-planes",
                self.header.dims[0], self.header.dims[1]
            )));
        }
        if self.written + len > self.header.voxel_count() {
            return Err(self.invalid(format!(
                "slab of {len} samples goes past the end of the volume ({} of {} written)",
                self.written,
                self.header.voxel_count()
            )));
        }
        let result = with_voxels!(data, |v| self.put(v.as_slice()));
        if let Err(e) = result {
            self.failed = true;
            return Err(VolumeError::io(&self.data_path, e));
        }
        self.written += len;
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(), VolumeError> {
        let StreamWriter { sink, data_path: path, companion, header, epilogue, written, failed, .. } = *self;
        let total = header.voxel_count();
        if failed || written != total {
            // Dropping the sink removes the temporary file.
            drop(sink);
            let size = header.scalar_type.size_bytes() as u64;
            return Err(VolumeError::SizeMismatch {
                path,
                field: "samples written".into(),
                expected: total * size,
                found: written * size,
            });
        }
        let io_err = |e| VolumeError::io(&path, e);
        let out = sink.finish().map_err(io_err)?;
        let stored = out.count;
        let mut out = out.inner.into_inner().map_err(|e| io_err(e.into_error()))?;
        let mut companion_bytes = None;
        for extra in epilogue(stored) {
            match extra {
                Extra::Patch { offset, bytes } => {
                    let file = out.file();
                    file.seek(SeekFrom::Start(offset)).and_then(|_| file.write_all(&bytes)).map_err(io_err)?;
                }
                Extra::Companion(bytes) => companion_bytes = Some(bytes),
            }
        }
        let companion = match (companion, companion_bytes) {
            (Some(p), Some(bytes)) => {
                let mut c = OutputFile::create(&p)?;
                c.file().write_all(&bytes).map_err(|e| VolumeError::io(&p, e))?;
                Some(c)
            }
            _ => None,
        };
        out.commit()?;
        companion.map_or(Ok(()), OutputFile::commit)
    }
}
