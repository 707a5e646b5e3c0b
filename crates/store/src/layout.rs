//! Where a brick's samples lie in a multiscale store (format 4): its chunk of the level's
//! array, and its *ghost shell* in the level's ghost array.
//!
//! A brick's stored region is its chunk's box (`[c·B, (c+1)·B)` per axis, within the volume)
//! plus a shell around it: the ghost layer before it, and after it the shared boundary position
//! and the ghost layer. Reading a brick from the level array alone needs up to 27 chunks
//! decoded; the shell, written once at convert time, holds exactly the samples of the stored
//! region outside the chunk, in the region's order (z, y, x), so a brick reads as two inner
//! chunks: its own and its shell. The shell array costs `((B + 3)³ − B³) / B³` (31 % at 32)
//! more samples before compression; the level arrays stay plain Zarr for other tools.
//!
//! Both arrays are sharded (Zarr v3 `sharding_indexed`): a shard holds one z-layer of
//! [`SHARD_BRICKS`]² chunks (or shells), so a volume is a few thousand files, not one per brick,
//! and each shard is written whole from one slab of planes.

use sortfirst_volume::BrickGrid;

/// Chunks (bricks) per shard along x and y; a shard is one chunk deep in z.
pub const SHARD_BRICKS: usize = 8;

/// Samples in a shell slot: the largest shell any brick of this brick size and ghost width has
/// (an interior brick's), `(B + 1 + 2·ghost)³ − B³`. Smaller shells (bricks at the volume's
/// faces) fill the front of their slot; the rest is zero.
pub fn shell_len(brick_size: usize, ghost: usize) -> usize {
    (brick_size + 1 + 2 * ghost).pow(3) - brick_size.pow(3)
}

/// One row (fixed `y`, `z`) of a brick's stored region.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    /// Index of the row's first sample in the region (x fastest).
    pub region: usize,
    /// Volume coordinates of the row: its first x, its y and z.
    pub start: [usize; 3],
    /// The part of the row inside the brick's chunk: `(samples before it, its length)`; `None`
    /// when the whole row lies in the shell.
    pub inside: Option<(usize, usize)>,
}

/// The rows of brick `c`'s stored region, in the region's order, and where each meets the
/// brick's chunk. The shell is the concatenation, row by row, of the parts outside the chunk.
pub fn rows(grid: &BrickGrid, c: [usize; 3]) -> impl Iterator<Item = Row> {
    let (first, ext) = grid.stored(c);
    let b = grid.brick_size();
    let dims = grid.dims();
    let lo: [usize; 3] = std::array::from_fn(|a| c[a] * b);
    let hi: [usize; 3] = std::array::from_fn(|a| ((c[a] + 1) * b).min(dims[a]));
    let x_inside = (lo[0] - first[0], hi[0] - lo[0]);
    (0..ext[2]).flat_map(move |dz| {
        (0..ext[1]).map(move |dy| {
            let (y, z) = (first[1] + dy, first[2] + dz);
            let inside = ((lo[1]..hi[1]).contains(&y) && (lo[2]..hi[2]).contains(&z)).then_some(x_inside);
            Row { region: ext[0] * (dy + ext[1] * dz), start: [first[0], y, z], inside }
        })
    })
}

/// Index in brick `c`'s chunk (`B`³, x fastest) of the volume position `p` inside it.
pub fn chunk_index(b: usize, c: [usize; 3], p: [usize; 3]) -> usize {
    (p[0] - c[0] * b) + b * ((p[1] - c[1] * b) + b * (p[2] - c[2] * b))
}

/// Brick `c`'s stored region from its chunk and its shell (what [`split`] made).
pub fn assemble<T: Copy + Default>(grid: &BrickGrid, c: [usize; 3], chunk: &[T], shell: &[T]) -> Vec<T> {
    let (_, ext) = grid.stored(c);
    let b = grid.brick_size();
    let mut out = vec![T::default(); ext.iter().product()];
    let mut s = 0;
    for row in rows(grid, c) {
        let dst = &mut out[row.region..row.region + ext[0]];
        match row.inside {
            Some((pre, len)) => {
                dst[..pre].copy_from_slice(&shell[s..s + pre]);
                let from = chunk_index(b, c, [row.start[0] + pre, row.start[1], row.start[2]]);
                dst[pre..pre + len].copy_from_slice(&chunk[from..from + len]);
                let post = ext[0] - pre - len;
                dst[pre + len..].copy_from_slice(&shell[s + pre..s + pre + post]);
                s += pre + post;
            }
            None => {
                dst.copy_from_slice(&shell[s..s + ext[0]]);
                s += ext[0];
            }
        }
    }
    out
}

/// Writes brick `c`'s shell into `shell` (its slot, zeroed past the shell), taking each row of
/// the stored region from `row(start, len)` (the volume's samples `start .. start + len` along x).
pub fn split<'a, T: Copy + Default + 'a>(
    grid: &BrickGrid,
    c: [usize; 3],
    shell: &mut [T],
    row: impl Fn([usize; 3], usize) -> &'a [T],
) {
    let (_, ext) = grid.stored(c);
    let mut s = 0;
    for r in rows(grid, c) {
        let src = row(r.start, ext[0]);
        let mut put = |part: &[T]| {
            shell[s..s + part.len()].copy_from_slice(part);
            s += part.len();
        };
        match r.inside {
            Some((pre, len)) => {
                put(&src[..pre]);
                put(&src[pre + len..]);
            }
            None => put(src),
        }
    }
    shell[s..].fill(T::default());
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every brick of odd-sized grids, split from a volume and assembled from its chunk and
    /// shell, is its stored region; the shell fits its slot.
    #[test]
    fn split_then_assemble_is_the_stored_region() {
        for (dims, b) in [([13, 9, 7], 4), ([8, 8, 8], 4), ([5, 17, 2], 4), ([2, 2, 2], 2), ([33, 3, 40], 8)] {
            let grid = BrickGrid::new(dims, b, 1).unwrap();
            let at = |p: [usize; 3]| (p[0] + dims[0] * (p[1] + dims[1] * p[2])) as u32;
            let volume: Vec<u32> = (0..dims.iter().product::<usize>() as u32).collect();
            for i in 0..grid.n_bricks() {
                let c = grid.coords(i);
                let chunk: Vec<u32> = (0..b * b * b)
                    .map(|k| {
                        let p = [c[0] * b + k % b, c[1] * b + (k / b) % b, c[2] * b + k / (b * b)];
                        if (0..3).all(|a| p[a] < dims[a]) {
                            at(p)
                        } else {
                            u32::MAX
                        }
                    })
                    .collect();
                let mut shell = vec![7; shell_len(b, 1)];
                split(&grid, c, &mut shell, |p, len| &volume[at(p) as usize..at(p) as usize + len]);
                let (first, ext) = grid.stored(c);
                let want: Vec<u32> = (0..ext.iter().product::<usize>())
                    .map(|k| {
                        at([first[0] + k % ext[0], first[1] + (k / ext[0]) % ext[1], first[2] + k / (ext[0] * ext[1])])
                    })
                    .collect();
                assert_eq!(assemble(&grid, c, &chunk, &shell), want, "dims {dims:?} brick {c:?}");
                let used = want.len() - (0..3).map(|a| (((c[a] + 1) * b).min(dims[a])) - c[a] * b).product::<usize>();
                assert!(shell[used..].iter().all(|&v| v == 0), "slot past the shell zeroed");
            }
        }
    }
}
