//! Writing a store: a volume (from a file, from memory or from a generator) streamed into a Zarr
//! v3 array one layer of chunks at a time.
//!
//! Layout: shape `[nz, ny, nx]` (Zarr's C order, so `zarr.open(path)[:][k, j, i]` is sample
//! `(i, j, k)`), the volume's stored type, a regular grid of `brick_size`³ chunks (edge chunks
//! partial: the samples past the volume are zero), chunk keys `c/z/y/x`, and the codec chain
//! of [`Codec`]. Chunk `c` holds samples `[c·B, (c+1)·B)`, which brick `c` owns (its owned range
//! `[c·B, min((c+1)·B, dims−1)]` adds one shared boundary position); a brick's stored region,
//! one ghost layer wider, reaches into the neighbouring chunks, which [`crate::BrickStore`]
//! reads too.
//!
//! Streaming: the writer takes slabs of `brick_size` whole z-planes (one chunk layer), writes
//! their chunks and folds every plane into the min/max of each brick whose stored region holds
//! it. No slab overlap is needed: a plane is seen once and counted towards every brick that
//! stores it (ghost planes included). The bin masks follow at the end from each brick's min and
//! max and the volume's range (see [`crate::metadata`] for why that equals the per-cell union),
//! so memory stays at one slab whatever the volume's size.
//!
//! Atomicity: the array is written into a temporary directory next to the destination, its
//! `zarr.json` (the one file that makes it an array, and the one holding the sortfirst
//! attributes) last, and the directory is renamed into place only then. An error or a panic
//! removes the temporary directory; a killed process leaves it behind under its temporary name
//! (`.NAME.partial-HOST-PID-N`), without `zarr.json`, so it never looks like a store. The next
//! convert to the same destination removes such leftovers whose process is gone: written on
//! this host (the host name is in the name, so on a file system shared by several nodes a live
//! convert of another node is never touched) by a process that no longer exists
//! (`kill(pid, 0)` fails with `ESRCH`); it reports each one it removes or leaves
//! ([`StoreSummary::stale_partials`]). Leftovers of other hosts, of older versions (named
//! `.NAME.partial-PID-N`, no host) and of live processes are left, and reported. zarrs syncs
//! every file it writes (`fsync`) before returning, and the parent directory is synced after
//! the rename, so a finished convert survives a power failure too; the per-chunk syncs are
//! also what bounds the write speed of small chunks.

use crate::codec::{zarr_data_type, zero_fill, Codec, StoreScalar};
use crate::error::StoreError;
use crate::metadata::{StoreMetadata, ATTRIBUTE, FORMAT_VERSION};
use crate::zarr_input::ZarrInput;
use rayon::prelude::*;
use sortfirst_volume::bricks::{BinMapping, ValueRange, DEFAULT_GHOST};
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::output::{temporary_sibling, Temporary};
use sortfirst_volume::volume::MAX_DIM;
use sortfirst_volume::{formats, memory, BrickGrid, Scalar, ScalarType, Volume, VolumeHeader, VoxelData};
use std::borrow::Cow;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::array::{Array, ArrayBuilder, CodecOptions};
use zarrs::filesystem::FilesystemStore;

/// What a convert wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct StoreSummary {
    /// The store's path (the `out` argument).
    pub path: PathBuf,
    pub header: VolumeHeader,
    pub brick_size: usize,
    pub codec: Codec,
    /// Bricks per axis and in all.
    pub brick_counts: [usize; 3],
    pub n_bricks: usize,
    /// Chunks written (one per `brick_size`³ block of samples, edge chunks included).
    pub n_chunks: usize,
    /// The volume's stored minimum and maximum.
    pub value_range: [f32; 2],
    /// Bytes of the samples in memory.
    pub sample_bytes: u64,
    /// Bytes of the store's files on disk (chunks and metadata).
    pub stored_bytes: u64,
    /// Temporary directories of earlier converts to the same destination found beside it:
    /// removed when their process is gone, else left (see the module documentation).
    pub stale_partials: Vec<StalePartial>,
}

/// A temporary directory of another convert to the same destination, found before writing.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StalePartial {
    pub path: PathBuf,
    /// Whether this convert removed it (its process, on this host, is gone).
    pub removed: bool,
    /// Why it was removed or left, for the user.
    pub why: String,
}

/// Converts the volume file `input` (any format [`formats::read_volume`] reads) into a store at
/// `out`, with chunks and bricks of `brick_size` samples per axis, compressed with `codec`.
/// `progress(done, total)` is told the z-planes written after each chunk layer.
///
/// The input is read whole, so it must fit the memory limit ([`memory::check_fits`]); a larger
/// file gives [`StoreError::TooLarge`] before anything is read or written. (Generated volumes of
/// any size stream through [`convert_generated`].) `out` must not exist.
///
/// A directory `input` is a Zarr v3 array: a store (rebricked, e.g. to another brick size or
/// codec, its metadata recomputed from the samples) or a plain array another tool wrote (see
/// [`crate::ZarrInput`]). It is streamed a slab at a time, never whole in memory.
pub fn convert(
    input: &Path,
    out: &Path,
    brick_size: usize,
    codec: Codec,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<StoreSummary, StoreError> {
    if input.is_dir() {
        check_output(out)?;
        let src = ZarrInput::open(input)?;
        return match src.header().scalar_type {
            ScalarType::U8 => from_zarr::<u8>(&src, out, brick_size, codec, progress),
            ScalarType::U16 => from_zarr::<u16>(&src, out, brick_size, codec, progress),
            ScalarType::I16 => from_zarr::<i16>(&src, out, brick_size, codec, progress),
            ScalarType::F32 => from_zarr::<f32>(&src, out, brick_size, codec, progress),
        };
    }
    let header = formats::read_header(input).map_err(|e| StoreError::volume(input, "reading the header", e))?;
    let what = format!(
        "convert reads the input whole before bricking it; a {:?} {} volume ({}) does not fit in memory \
         (files larger than memory cannot be converted yet; generated volumes of any size can, with convert_generated)",
        header.dims,
        header.scalar_type,
        memory::human_bytes(header.data_bytes())
    );
    memory::check_fits(&format!("{} ({:?} {})", input.display(), header.dims, header.scalar_type), header.data_bytes())
        .map_err(|e| StoreError::volume(input, &what, e))?;
    check_output(out)?;
    let volume = formats::read_volume(input).map_err(|e| StoreError::volume(input, &what, e))?;
    convert_volume(&volume, out, brick_size, codec, progress)
}

/// Converts a volume in memory into a store at `out` (see [`convert`]).
pub fn convert_volume(
    volume: &Volume,
    out: &Path,
    brick_size: usize,
    codec: Codec,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<StoreSummary, StoreError> {
    let header = volume.header();
    let plane = header.dims[0] * header.dims[1];
    sortfirst_volume::with_voxels!(volume.data(), |v| write_store(&header, out, brick_size, codec, progress, |z| {
        Ok(Cow::Borrowed(&v[z.start * plane..z.end * plane]))
    }))
}

/// Generates a volume with [`generate::fill_slab`] straight into a store at `out`, one chunk
/// layer (`brick_size` z-planes) at a time, so a volume far larger than memory (2048×1024×1878)
/// never exists whole: memory use is about one slab of f32 values plus one of samples. The
/// samples equal those of [`generate::generate`] (header: unit spacing, origin 0).
///
/// With `mirror`, the store holds the generated volume followed along that axis by its mirror
/// image, "two copies mirrored back to back" as the paper doubles the visible male to
/// 2048×2048×1878: the stored dims double along the axis, and stored sample `j ≥ n` along it is
/// generated sample `2n − 1 − j`. Only the original half is generated.
#[allow(clippy::too_many_arguments)]
pub fn convert_generated(
    kind: GeneratorKind,
    dims: [usize; 3],
    scalar_type: ScalarType,
    mirror: Option<MirrorAxis>,
    out: &Path,
    brick_size: usize,
    codec: Codec,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<StoreSummary, StoreError> {
    check_dims(out, dims)?;
    let stored = mirror.map_or(dims, |m| m.doubled(dims));
    check_dims(out, stored)?;
    let header = generate::header(stored, scalar_type);
    // The stored slab and, when mirrored, the generated one it is copied from.
    let planes = stored[0] * stored[1] + mirror.map_or(0, |_| dims[0] * dims[1]);
    let slab_bytes = (brick_size.min(stored[2]) * planes * 4) as u64;
    memory::check_fits(&format!("a slab of {brick_size} generated planes of {stored:?}"), slab_bytes)
        .map_err(|e| StoreError::volume(out, "generating slab by slab", e))?;
    let source = MirroredSource { kind, dims, mirror };
    match scalar_type {
        ScalarType::U8 => generated::<u8>(&source, &header, out, brick_size, codec, progress),
        ScalarType::U16 => generated::<u16>(&source, &header, out, brick_size, codec, progress),
        ScalarType::I16 => generated::<i16>(&source, &header, out, brick_size, codec, progress),
        ScalarType::F32 => generated::<f32>(&source, &header, out, brick_size, codec, progress),
    }
}

/// The axis along which [`convert_generated`] appends a mirror image of the generated volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum MirrorAxis {
    X,
    Y,
    Z,
}

impl MirrorAxis {
    fn index(self) -> usize {
        match self {
            MirrorAxis::X => 0,
            MirrorAxis::Y => 1,
            MirrorAxis::Z => 2,
        }
    }

    /// `dims` with this axis doubled.
    pub fn doubled(self, mut dims: [usize; 3]) -> [usize; 3] {
        dims[self.index()] *= 2;
        dims
    }
}

impl std::str::FromStr for MirrorAxis {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "x" => Ok(MirrorAxis::X),
            "y" => Ok(MirrorAxis::Y),
            "z" => Ok(MirrorAxis::Z),
            _ => Err(format!("mirror axis `{s}`: expected x, y or z")),
        }
    }
}

/// A generator sampled at `dims`, doubled by its mirror image along `mirror`.
struct MirroredSource {
    kind: GeneratorKind,
    dims: [usize; 3],
    mirror: Option<MirrorAxis>,
}

impl MirroredSource {
    /// The generator values of the stored z-planes `z` into `values` (resized), `x` fastest;
    /// `scratch` holds the generated planes a mirrored slab is copied from.
    fn fill(&self, z: Range<usize>, values: &mut Vec<f32>, scratch: &mut Vec<f32>) {
        let [nx, ny, nz] = self.dims;
        let plane = nx * ny;
        let Some(axis) = self.mirror else {
            values.resize(z.len() * plane, 0.0);
            return generate::fill_slab(self.kind, self.dims, z, values);
        };
        if axis == MirrorAxis::Z {
            values.resize(z.len() * plane, 0.0);
            let front = z.start.min(nz)..z.end.min(nz);
            let (head, tail) = values.split_at_mut(front.len() * plane);
            if !front.is_empty() {
                generate::fill_slab(self.kind, self.dims, front, head);
            }
            let back = z.start.max(nz)..z.end.max(nz);
            if !back.is_empty() {
                // Stored plane back.start + k is generated plane 2nz − 1 − back.start − k.
                let src = 2 * nz - back.end..2 * nz - back.start;
                scratch.resize(src.len() * plane, 0.0);
                generate::fill_slab(self.kind, self.dims, src, scratch);
                for (out, from) in tail.chunks_exact_mut(plane).zip(scratch.chunks_exact(plane).rev()) {
                    out.copy_from_slice(from);
                }
            }
            return;
        }
        scratch.resize(z.len() * plane, 0.0);
        generate::fill_slab(self.kind, self.dims, z.clone(), scratch);
        let [sx, sy, _] = axis.doubled(self.dims);
        values.resize(z.len() * sx * sy, 0.0);
        values.par_chunks_exact_mut(sx * sy).zip(scratch.par_chunks_exact(plane)).for_each(|(out, from)| {
            for (j, row) in out.chunks_exact_mut(sx).enumerate() {
                let from_row = &from[j.min(2 * ny - 1 - j) * nx..][..nx];
                row[..nx].copy_from_slice(from_row);
                if axis == MirrorAxis::X {
                    for (v, f) in row[nx..].iter_mut().zip(from_row.iter().rev()) {
                        *v = *f;
                    }
                }
            }
        });
    }
}

fn generated<T: StoreScalar>(
    source: &MirroredSource,
    header: &VolumeHeader,
    out: &Path,
    brick_size: usize,
    codec: Codec,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<StoreSummary, StoreError> {
    let (mut values, mut scratch) = (Vec::new(), Vec::new());
    write_store::<T>(header, out, brick_size, codec, progress, |z| {
        source.fill(z, &mut values, &mut scratch);
        // As generate::generate quantises (its quantize_into is private to the volume crate).
        let samples = values
            .par_iter()
            .with_min_len(4096)
            .map(|&v| T::from_f32(generate::quantize(v, T::TYPE)))
            .collect::<Vec<T>>();
        Ok(Cow::Owned(samples))
    })
}

fn from_zarr<T: StoreScalar>(
    src: &ZarrInput,
    out: &Path,
    brick_size: usize,
    codec: Codec,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<StoreSummary, StoreError> {
    let header = src.header();
    let mut planes = PlaneBuffer::new(src)?;
    write_store::<T>(&header, out, brick_size, codec, progress, |z| {
        let data = planes.get(z)?;
        Ok(Cow::Owned(T::slice(&data).expect("slab in the array's type").to_vec()))
    })
}

/// Writes the Zarr array `input` (a store or a plain array, see [`crate::ZarrInput`]) as the
/// volume file `out`, in the format its name says ([`formats::create_writer`]), a slab of
/// whole chunk layers at a time: the volume is never whole in memory. `progress(done, total)`
/// is told the z-planes written. Returns the header written.
pub fn export(input: &Path, out: &Path, progress: &mut dyn FnMut(usize, usize)) -> Result<VolumeHeader, StoreError> {
    let src = ZarrInput::open(input)?;
    let header = src.header();
    let mut planes = PlaneBuffer::new(&src)?;
    let step = planes.depth;
    let mut writer = formats::create_writer(out, &header).map_err(|e| StoreError::output(out, e))?;
    let nz = header.dims[2];
    for z0 in (0..nz).step_by(step) {
        let z = z0..(z0 + step).min(nz);
        writer.write_slab(&planes.get(z.clone())?).map_err(|e| StoreError::output(out, e))?;
        progress(z.end, nz);
    }
    writer.finish().map_err(|e| StoreError::output(out, e))?;
    Ok(header)
}

/// The z-planes of a Zarr input, read a whole chunk layer at a time (so that a plain array
/// whose chunks are deeper than the slabs asked for decodes each chunk about once) and kept
/// until a later plane is asked for.
struct PlaneBuffer<'a> {
    src: &'a ZarrInput,
    /// Planes per chunk layer of the input.
    depth: usize,
    /// The planes held, and their samples.
    held: Range<usize>,
    data: Option<VoxelData>,
}

impl<'a> PlaneBuffer<'a> {
    /// Checks that two chunk layers of planes (what a read holds at most) fit the memory limit.
    fn new(src: &'a ZarrInput) -> Result<Self, StoreError> {
        let h = src.header();
        let depth = src.slab_planes().clamp(1, h.dims[2]);
        let bytes = (2 * depth * h.dims[0] * h.dims[1] * h.scalar_type.size_bytes()) as u64;
        memory::check_fits(&format!("reading {depth} planes at a time of {:?} {}", h.dims, h.scalar_type), bytes)
            .map_err(|e| StoreError::volume(src.path(), "reading slab by slab", e))?;
        Ok(Self { src, depth, held: 0..0, data: None })
    }

    /// The samples of planes `z` (ascending requests reuse what is held).
    fn get(&mut self, z: Range<usize>) -> Result<VoxelData, StoreError> {
        if z.start < self.held.start || z.end > self.held.end {
            let nz = self.src.header().dims[2];
            let lo = z.start / self.depth * self.depth;
            let hi = (z.end.div_ceil(self.depth) * self.depth).min(nz);
            self.data = Some(self.src.read_slab(lo..hi)?);
            self.held = lo..hi;
        }
        let data = self.data.as_ref().expect("planes held");
        let h = self.src.header();
        let plane = h.dims[0] * h.dims[1];
        let (a, b) = ((z.start - self.held.start) * plane, (z.end - self.held.start) * plane);
        Ok(sortfirst_volume::with_voxels!(data, |v| Scalar::wrap(v[a..b].to_vec())))
    }
}

/// `out` must not exist and must have a name.
fn check_output(out: &Path) -> Result<(), StoreError> {
    if out.file_name().is_none() {
        return Err(StoreError::InvalidArgument {
            path: out.to_path_buf(),
            argument: "out",
            message: "the store path needs a final name".into(),
        });
    }
    if out.symlink_metadata().is_ok() {
        return Err(StoreError::Exists { path: out.to_path_buf() });
    }
    Ok(())
}

fn check_dims(out: &Path, dims: [usize; 3]) -> Result<(), StoreError> {
    if dims.iter().all(|&d| d >= 1 && d as u64 <= MAX_DIM) {
        return Ok(());
    }
    Err(StoreError::InvalidArgument {
        path: out.to_path_buf(),
        argument: "dims",
        message: format!("{dims:?}: every dimension must be between 1 and {MAX_DIM}"),
    })
}

/// The directory `out` is written in, and the prefix of its temporary directories' names.
fn partial_prefix(out: &Path) -> (PathBuf, String) {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    (parent, format!(".{name}.partial-"))
}

/// Whether process `pid` exists on this host: `kill(pid, 0)` succeeds, or fails for another
/// reason than `ESRCH` (`EPERM`: it exists, under another user).
fn process_exists(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else { return false };
    if pid <= 0 {
        // 0 and negative pids name process groups, never a convert.
        return true;
    }
    // SAFETY: signal 0 only checks that the process exists; nothing is sent.
    if unsafe { libc::kill(pid, 0) } == 0 {
        return true;
    }
    std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

/// Removes the temporary directories of earlier converts to `out` whose process, on this host,
/// is gone, and reports every such directory found (removed or left, and why).
fn remove_stale_partials(out: &Path) -> Vec<StalePartial> {
    let (parent, prefix) = partial_prefix(out);
    let host = sortfirst_volume::output::host_name();
    let Ok(entries) = std::fs::read_dir(&parent) else { return Vec::new() };
    let mut found = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(&prefix) else { continue };
        let path = entry.path();
        if !entry.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        // HOST-PID-N (HOST may hold '-'), or PID-N from versions before the host was named.
        let parts: Vec<&str> = rest.rsplitn(3, '-').collect();
        let pid = parts.get(1).and_then(|p| p.parse::<u32>().ok());
        let (removed, why) = match (parts.as_slice(), pid) {
            ([n, _, h], Some(pid)) if n.parse::<u64>().is_ok() => {
                if *h != host {
                    (false, format!("written on host {h}; remove it there when no convert runs"))
                } else if process_exists(pid) {
                    (false, format!("process {pid} on this host is running"))
                } else {
                    match std::fs::remove_dir_all(&path) {
                        Ok(()) => (true, format!("process {pid} on this host is gone")),
                        Err(e) => (false, format!("process {pid} is gone, but it cannot be removed: {e}")),
                    }
                }
            }
            ([n, _], Some(pid)) if n.parse::<u64>().is_ok() => (
                false,
                format!("no host in its name (an older sortfirst, process {pid}); remove it if no convert writes it"),
            ),
            _ => continue,
        };
        found.push(StalePartial { path, removed, why });
    }
    found.sort_by(|a, b| a.path.cmp(&b.path));
    found
}

/// A fresh temporary directory `.NAME.partial-HOST-PID-N` beside `out`, registered so that a signal
/// removes it ([`Temporary`]).
fn temp_dir_for(out: &Path) -> Result<Temporary, StoreError> {
    let dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = out.file_name().map(PathBuf::from).unwrap_or_default();
    let tmp = Temporary::register(temporary_sibling(&dir.join(name), "partial"));
    std::fs::create_dir(tmp.path())
        .map_err(|e| StoreError::io(tmp.path(), "create the temporary store directory", e))?;
    Ok(tmp)
}

/// The writer behind every convert: slabs of whole z-planes from `slab(z_range)` (exactly the
/// planes asked for, `x` fastest), one chunk layer each.
fn write_store<'s, T: StoreScalar>(
    header: &VolumeHeader,
    out: &Path,
    brick_size: usize,
    codec: Codec,
    progress: &mut dyn FnMut(usize, usize),
    mut slab: impl FnMut(Range<usize>) -> Result<Cow<'s, [T]>, StoreError>,
) -> Result<StoreSummary, StoreError> {
    debug_assert_eq!(header.scalar_type, T::TYPE);
    check_output(out)?;
    check_dims(out, header.dims)?;
    let dims = header.dims;
    let grid = BrickGrid::new(dims, brick_size, DEFAULT_GHOST).map_err(|e| StoreError::InvalidArgument {
        path: out.to_path_buf(),
        argument: "brick_size",
        message: e.to_string(),
    })?;
    let b = brick_size;
    let chunk_counts = dims.map(|d| d.div_ceil(b));
    let type_size = T::TYPE.size_bytes();
    let plane = dims[0] * dims[1];
    // One slab, plus one chunk buffer per thread.
    let need = (b.min(dims[2]) * plane + b * b * b * rayon::current_num_threads()) * type_size;
    memory::check_fits(&format!("a slab of {b} planes of {dims:?} {}", T::TYPE), need as u64)
        .map_err(|e| StoreError::volume(out, "writing slab by slab", e))?;

    let stale_partials = remove_stale_partials(out);
    let tmp = temp_dir_for(out)?;
    let store = FilesystemStore::new(tmp.path()).map_err(|e| StoreError::zarr(tmp.path(), "create the store", e))?;
    let chain = codec.bytes_to_bytes(type_size).map_err(|m| StoreError::InvalidArgument {
        path: out.to_path_buf(),
        argument: "codec",
        message: m,
    })?;
    let shape: Vec<u64> = [dims[2], dims[1], dims[0]].iter().map(|&d| d as u64).collect();
    let mut array = ArrayBuilder::new(shape, vec![b as u64; 3], zarr_data_type(T::TYPE), zero_fill(T::TYPE))
        .bytes_to_bytes_codecs(chain)
        .dimension_names(Some(["z", "y", "x"]))
        .build(Arc::new(store), "/")
        .map_err(|e| StoreError::zarr(tmp.path(), "create the array", e))?;

    let [cx, cy, _] = grid.counts();
    let mut ranges: Vec<ValueRange> = vec![[f32::INFINITY, f32::NEG_INFINITY]; grid.n_bricks()];
    for cz in 0..chunk_counts[2] {
        let z = cz * b..((cz + 1) * b).min(dims[2]);
        let data = slab(z.clone())?;
        assert_eq!(data.len(), z.len() * plane, "slab of planes {z:?}");
        // Per plane, per brick column: the min/max over the brick's stored x and y ranges.
        let per_plane: Vec<Vec<ValueRange>> = data.par_chunks(plane).map(|p| column_ranges(p, &grid)).collect();
        for (dz, cols) in per_plane.iter().enumerate() {
            let zabs = z.start + dz;
            for bz in (zabs / b).saturating_sub(1)..=(zabs / b + 1).min(grid.counts()[2] - 1) {
                let (first, ext) = grid.stored([0, 0, bz]);
                if zabs < first[2] || zabs >= first[2] + ext[2] {
                    continue;
                }
                let layer = &mut ranges[bz * cx * cy..(bz + 1) * cx * cy];
                for (r, c) in layer.iter_mut().zip(cols) {
                    *r = [r[0].min(c[0]), r[1].max(c[1])];
                }
            }
        }
        write_chunk_layer(&array, tmp.path(), &data, dims, b, cz, &chunk_counts)?;
        drop(data);
        progress(z.end, dims[2]);
    }

    // Every sample lies in some brick's stored region, so the bricks' ranges give the volume's.
    let value_range = ranges.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |a, r| [a[0].min(r[0]), a[1].max(r[1])]);
    let mapping = BinMapping { min: value_range[0], max: value_range[1] };
    let bins = ranges.iter().map(|r| mapping.bins_spanning(*r)).collect();
    let meta = StoreMetadata {
        format_version: FORMAT_VERSION,
        checksummed: true,
        header: header.clone(),
        value_range,
        brick_size: b,
        ghost: DEFAULT_GHOST,
        bins,
        ranges,
    };
    array.attributes_mut().insert(ATTRIBUTE.to_string(), meta.to_json());
    array.store_metadata().map_err(|e| StoreError::zarr(tmp.path(), "write zarr.json", e))?;
    drop(array);
    let stored_bytes = dir_bytes(tmp.path())?;
    if out.symlink_metadata().is_ok() {
        return Err(StoreError::Exists { path: out.to_path_buf() });
    }
    std::fs::rename(tmp.path(), out).map_err(|e| StoreError::io(out, "rename the finished store into place", e))?;
    tmp.keep();
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        // Makes the rename durable; a failure here leaves a complete store, so it is not fatal.
        let _ = std::fs::File::open(parent).and_then(|d| d.sync_all());
    }
    Ok(StoreSummary {
        path: out.to_path_buf(),
        header: header.clone(),
        brick_size: b,
        codec,
        brick_counts: grid.counts(),
        n_bricks: grid.n_bricks(),
        n_chunks: chunk_counts.iter().product(),
        value_range,
        sample_bytes: header.data_bytes(),
        stored_bytes,
        stale_partials,
    })
}

/// For one z-plane: per brick column `(bx, by)` (x fastest), the min and max of the plane's
/// samples inside the brick's stored x and y ranges.
fn column_ranges<T: Scalar>(p: &[T], grid: &BrickGrid) -> Vec<ValueRange> {
    let [nx, ny, _] = grid.dims();
    let [cx, cy, _] = grid.counts();
    let xs: Vec<Range<usize>> = (0..cx)
        .map(|bx| {
            let (f, e) = grid.stored([bx, 0, 0]);
            f[0]..f[0] + e[0]
        })
        .collect();
    // Per row, per x brick.
    let mut rows = Vec::with_capacity(ny * cx);
    for row in p.chunks_exact(nx) {
        for x in &xs {
            let s = &row[x.clone()];
            let (mut lo, mut hi) = (s[0], s[0]);
            for &v in &s[1..] {
                if v < lo {
                    lo = v;
                }
                if v > hi {
                    hi = v;
                }
            }
            rows.push([lo.to_f32(), hi.to_f32()]);
        }
    }
    let mut out = vec![[f32::INFINITY, f32::NEG_INFINITY]; cx * cy];
    for by in 0..cy {
        let (f, e) = grid.stored([0, by, 0]);
        for j in f[1]..f[1] + e[1] {
            for bx in 0..cx {
                let (r, c) = (&mut out[bx + cx * by], rows[bx + cx * j]);
                *r = [r[0].min(c[0]), r[1].max(c[1])];
            }
        }
    }
    out
}

/// Encodes and writes the chunks of chunk layer `cz` from `data` (its planes), in parallel.
/// Edge chunks are padded with zeros past the volume; every chunk is written, even one that is
/// all fill value, so that a missing chunk always means damage.
fn write_chunk_layer<T: StoreScalar>(
    array: &Array<FilesystemStore>,
    tmp: &Path,
    data: &[T],
    dims: [usize; 3],
    b: usize,
    cz: usize,
    chunk_counts: &[usize; 3],
) -> Result<(), StoreError> {
    let [nx, ny, _] = dims;
    let planes = data.len() / (nx * ny);
    let options = CodecOptions::default().with_store_empty_chunks(true);
    (0..chunk_counts[0] * chunk_counts[1]).into_par_iter().try_for_each(|i| {
        let (ccx, ccy) = (i % chunk_counts[0], i / chunk_counts[0]);
        let mut buf = vec![T::default(); b * b * b];
        let (x0, y0) = (ccx * b, ccy * b);
        let w = b.min(nx - x0);
        for z in 0..planes {
            for y in 0..b.min(ny - y0) {
                let s = x0 + nx * ((y0 + y) + ny * z);
                let d = b * (y + b * z);
                buf[d..d + w].copy_from_slice(&data[s..s + w]);
            }
        }
        let indices = [cz as u64, ccy as u64, ccx as u64];
        array.store_chunk_opt(&indices, &buf[..], &options).map_err(|e| StoreError::WriteChunk {
            path: tmp.to_path_buf(),
            chunk: [ccx, ccy, cz],
            key: array.chunk_key(&indices).to_string(),
            source: Box::new(e),
        })
    })
}

/// Bytes of the regular files under `dir`.
fn dir_bytes(dir: &Path) -> Result<u64, StoreError> {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).map_err(|e| StoreError::io(&d, "list the store", e))? {
            let entry = entry.map_err(|e| StoreError::io(&d, "list the store", e))?;
            let meta = entry.metadata().map_err(|e| StoreError::io(entry.path(), "stat", e))?;
            if meta.is_dir() {
                stack.push(entry.path());
            } else {
                total += meta.len();
            }
        }
    }
    Ok(total)
}
