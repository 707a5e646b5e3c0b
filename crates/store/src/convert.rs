//! Writing a store: a volume (from a file, from memory or from a generator) streamed into a
//! multiscale store (format 4), one layer of chunks at a time.
//!
//! Layout (an OME-Zarr v0.5 image, [`crate::ome`]): a root group whose attributes hold `ome`
//! (the multiscales) and `sortfirst` (format version, level count); level `n` in the array `n`
//! (shape `[nz, ny, nx]` of that level, Zarr's C order, so `zarr.open_group(path)["0"][k, j, i]`
//! is sample `(i, j, k)`; its sortfirst attributes hold the level's header, value range and
//! per-brick masks and ranges, [`crate::metadata`]), sharded with `brick_size`³ inner chunks;
//! beside them `ghosts/n`, each brick's shell ([`crate::layout`]). Inner chunk `c` holds samples
//! `[c·B, (c+1)·B)` (edge chunks zero past the volume), which brick `c` owns (its owned range
//! `[c·B, min((c+1)·B, dims−1)]` adds one shared boundary position); the brick's stored region
//! is its chunk plus its shell. Level `n + 1` is level `n` halved by the mean of 2×2×2 blocks
//! ([`crate::pyramid`]), down to about one brick.
//!
//! Streaming: the writer takes slabs of `brick_size` whole z-planes (one chunk layer) into level
//! 0's [`LevelWriter`], which keeps the few planes a layer's shells reach past it, folds every
//! plane into the min/max of each brick whose stored region holds it, writes each finished
//! layer's shards (its inner chunks encoded in parallel), and feeds the averaged planes to the
//! next level. The bin masks follow at the end from each brick's min and max and the level's
//! range (see [`crate::metadata`] for why that equals the per-cell union), so memory stays at a
//! few planes per level whatever the volume's size.
//!
//! Atomicity: the store is written into a temporary directory next to the destination, the
//! root's `zarr.json` (the one file that makes it a store) last, and the directory is renamed
//! into place only then. An error or a panic
//! removes the temporary directory; a killed process leaves it behind under its temporary name
//! (`.NAME.partial-HOST-PID-N`), without `zarr.json`, so it never looks like a store. The next
//! convert to the same destination removes such leftovers whose process is gone: written on
//! this host (the host name is in the name, so on a file system shared by several nodes a live
//! convert of another node is never touched) by a process that no longer exists
//! (`kill(pid, 0)` fails with `ESRCH`); it reports each one it removes or leaves
//! ([`StoreSummary::stale_partials`]). Leftovers of other hosts, of older versions (named
//! `.NAME.partial-PID-N`, no host) and of live processes are left, and reported. Every file is
//! written through zarrs' file system store, which syncs it (`fsync`) before returning, and the
//! parent directory is synced after the rename, so a finished convert survives a power failure
//! too; with shards that is a few files per chunk layer, not one per brick.

use crate::codec::{Codec, StoreScalar};
use crate::error::StoreError;
use crate::layout::SHARD_BRICKS;
use crate::level_writer::LevelWriter;
use crate::metadata::{ATTRIBUTE, FORMAT_VERSION};
use crate::zarr_input::ZarrInput;
use crate::{ome, pyramid};
use rayon::prelude::*;
use sortfirst_volume::bricks::DEFAULT_GHOST;
use sortfirst_volume::generate::{self, GeneratorKind};
use sortfirst_volume::output::{temporary_sibling, Temporary};
use sortfirst_volume::volume::MAX_DIM;
use sortfirst_volume::{formats, memory, BrickGrid, Scalar, ScalarType, Volume, VolumeHeader, VoxelData};
use std::borrow::Cow;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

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
    /// The dims of every level written, finest first (level 0 is `header.dims`).
    pub levels: Vec<[usize; 3]>,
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

/// Generates a volume with [`generate::fill_slab_samples`] straight into a store at `out`, one chunk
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
    /// The samples of the stored z-planes `z` into `samples` (resized), `x` fastest; `scratch`
    /// holds the generated planes a mirrored slab is copied from.
    fn fill<T: Scalar>(&self, z: Range<usize>, samples: &mut Vec<T>, scratch: &mut Vec<T>) {
        let [nx, ny, nz] = self.dims;
        let plane = nx * ny;
        let Some(axis) = self.mirror else {
            samples.resize(z.len() * plane, T::default());
            return generate::fill_slab_samples(self.kind, self.dims, z, samples);
        };
        if axis == MirrorAxis::Z {
            samples.resize(z.len() * plane, T::default());
            let front = z.start.min(nz)..z.end.min(nz);
            let (head, tail) = samples.split_at_mut(front.len() * plane);
            if !front.is_empty() {
                generate::fill_slab_samples(self.kind, self.dims, front, head);
            }
            let back = z.start.max(nz)..z.end.max(nz);
            if !back.is_empty() {
                // Stored plane back.start + k is generated plane 2nz − 1 − back.start − k.
                let src = 2 * nz - back.end..2 * nz - back.start;
                scratch.resize(src.len() * plane, T::default());
                generate::fill_slab_samples(self.kind, self.dims, src, scratch);
                for (out, from) in tail.chunks_exact_mut(plane).zip(scratch.chunks_exact(plane).rev()) {
                    out.copy_from_slice(from);
                }
            }
            return;
        }
        scratch.resize(z.len() * plane, T::default());
        generate::fill_slab_samples(self.kind, self.dims, z.clone(), scratch);
        let [sx, sy, _] = axis.doubled(self.dims);
        samples.resize(z.len() * sx * sy, T::default());
        samples.par_chunks_exact_mut(sx * sy).zip(scratch.par_chunks_exact(plane)).for_each(|(out, from)| {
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
    let (mut samples, mut scratch) = (Vec::new(), Vec::new());
    write_store::<T>(header, out, brick_size, codec, progress, |z| {
        source.fill(z, &mut samples, &mut scratch);
        Ok(Cow::Owned(std::mem::take(&mut samples)))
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
/// planes asked for, `x` fastest), one chunk layer each, pushed into level 0's writer, which
/// feeds the coarser levels ([`LevelWriter`]).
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
    let type_size = T::TYPE.size_bytes();
    let plane = dims[0] * dims[1];
    // The slab, each level's window (B + 3 planes; the levels below take an eighth each), and
    // one shard buffer per thread.
    let shard = b * (SHARD_BRICKS * b).pow(2);
    let need = (b.min(dims[2]) * plane + (b + 3) * plane * 8 / 7 + shard * rayon::current_num_threads()) * type_size;
    memory::check_fits(&format!("a slab of {b} planes of {dims:?} {}", T::TYPE), need as u64)
        .map_err(|e| StoreError::volume(out, "writing slab by slab", e))?;

    let stale_partials = remove_stale_partials(out);
    let tmp = temp_dir_for(out)?;
    let store =
        Arc::new(FilesystemStore::new(tmp.path()).map_err(|e| StoreError::zarr(tmp.path(), "create the store", e))?);
    let levels = pyramid::level_count(dims, b);
    let mut writer = LevelWriter::<T>::new(&store, tmp.path(), header.clone(), b, codec, 0, levels)?;
    for z0 in (0..dims[2]).step_by(b) {
        let z = z0..(z0 + b).min(dims[2]);
        let data = slab(z.clone())?;
        assert_eq!(data.len(), z.len() * plane, "slab of planes {z:?}");
        writer.push(&data)?;
        drop(data);
        progress(z.end, dims[2]);
    }
    let metas = writer.finish()?;
    let group = |path: &str, attributes: serde_json::Map<String, serde_json::Value>| {
        GroupBuilder::new()
            .attributes(attributes)
            .build(store.clone(), path)
            .and_then(|g| g.store_metadata().map_err(Into::into))
            .map_err(|e| StoreError::zarr(tmp.path(), format!("write {path} zarr.json"), e))
    };
    group("/ghosts", serde_json::Map::new())?;
    // The root's zarr.json last: the one file that makes the directory a store.
    let name = out.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let headers: Vec<VolumeHeader> = metas.iter().map(|m| m.header.clone()).collect();
    let root = serde_json::Map::from_iter([
        ("ome".to_string(), ome::multiscales(&name, &headers)),
        (ATTRIBUTE.to_string(), serde_json::json!({"format_version": FORMAT_VERSION, "levels": levels})),
    ]);
    group("/", root)?;
    drop(store);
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
        levels: headers.iter().map(|h| h.dims).collect(),
        value_range: metas[0].value_range,
        sample_bytes: header.data_bytes(),
        stored_bytes,
        stale_partials,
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
