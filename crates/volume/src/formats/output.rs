//! Writing any format: temporary files renamed into place, and the one [`SlabWriter`] all
//! formats share.
//!
//! A format's writer only describes its file layout as a [`StreamSpec`] (header bytes before
//! the samples, compression, byte order, companion files such as a sidecar or a detached
//! header); [`StreamWriter`] streams the slabs, counts the samples and commits the files.

use super::{Compression, SlabWriter};
use crate::error::VolumeError;
use crate::scalar::{Scalar, VoxelData};
use crate::volume::VolumeHeader;
use crate::with_voxels;
use flate2::write::{GzEncoder, ZlibEncoder};
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A file being written under a temporary name (`.NAME.tmp-PID-N`) in its destination's
/// directory, so that the rename into place is atomic. Dropping it before
/// [`TempPath::commit`] removes the temporary file.
pub(crate) struct TempPath {
    tmp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl TempPath {
    /// Creates the temporary file for `dest`.
    pub fn create(dest: &Path) -> Result<(Self, File), VolumeError> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let name = dest
            .file_name()
            .ok_or_else(|| VolumeError::field(dest, "path", "the path names no file"))?
            .to_string_lossy();
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp_name = format!(".{name}.tmp-{}-{n}", std::process::id());
        let tmp = dest.parent().unwrap_or(Path::new("")).join(tmp_name);
        let file = File::create(&tmp).map_err(|e| VolumeError::io(dest, e))?;
        let guard = Self { tmp, dest: dest.to_path_buf(), committed: false };
        Ok((guard, file))
    }

    /// Writes `bytes` to a new temporary file for `dest`, synced, ready to commit.
    pub fn with_contents(dest: &Path, bytes: &[u8]) -> Result<Self, VolumeError> {
        let (guard, mut file) = Self::create(dest)?;
        file.write_all(bytes).and_then(|_| file.sync_all()).map_err(|e| VolumeError::io(dest, e))?;
        Ok(guard)
    }

    /// Renames the temporary file to its destination.
    pub fn commit(mut self) -> Result<(), VolumeError> {
        std::fs::rename(&self.tmp, &self.dest).map_err(|e| VolumeError::io(&self.dest, e))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Something written when the samples are complete, knowing the stored size of the data.
pub(crate) enum Extra {
    /// Overwrite bytes of the data file at `offset` (a size field in an attached header).
    Patch { offset: u64, bytes: Vec<u8> },
    /// Another file: a sidecar or a detached header, committed after the data file so that it
    /// never names missing data.
    Companion { path: PathBuf, bytes: Vec<u8> },
}

/// Called at `finish` with the bytes stored after the plain prefix (the compressed size when
/// compressing).
pub(crate) type Epilogue = Box<dyn FnOnce(u64) -> Vec<Extra>>;

/// A format's file layout, as a [`StreamWriter`] writes it.
pub(crate) struct StreamSpec {
    /// The file holding the samples.
    pub data_path: PathBuf,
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

type FileOut = Counter<BufWriter<File>>;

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
    // Declared before `temp` so that the file is closed before the temporary name is removed.
    sink: Sink,
    temp: TempPath,
    data_path: PathBuf,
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
        let (temp, file) = TempPath::create(&spec.data_path)?;
        let path = spec.data_path.clone();
        let mut file = BufWriter::new(file);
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
            temp,
            data_path: path,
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
        let StreamWriter { sink, temp, data_path: path, header, epilogue, written, failed, .. } = *self;
        let total = header.voxel_count();
        if failed || written != total {
            // Close the file before its temporary name is removed.
            drop(sink);
            drop(temp);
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
        let mut file = out.inner.into_inner().map_err(|e| io_err(e.into_error()))?;
        let mut companions = Vec::new();
        for extra in epilogue(stored) {
            match extra {
                Extra::Patch { offset, bytes } => {
                    file.seek(SeekFrom::Start(offset)).and_then(|_| file.write_all(&bytes)).map_err(io_err)?;
                }
                Extra::Companion { path, bytes } => companions.push(TempPath::with_contents(&path, &bytes)?),
            }
        }
        file.sync_all().map_err(io_err)?;
        drop(file);
        temp.commit()?;
        for c in companions {
            c.commit()?;
        }
        Ok(())
    }
}
