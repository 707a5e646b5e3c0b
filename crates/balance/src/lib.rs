//! Screen partitions for sort-first rendering and the load balancing that computes them (Moloney
//! et al., *Sort-First Parallel Volume Rendering*, TVCG 2011, §4.3 and §6.2).
//!
//! Pure algorithms: no I/O, no threads, no communication. The caller moves the bytes; this crate
//! makes the payloads ([`Stage1`], [`Stage2`], [`RowSplits`], [`Partition`], each with
//! `to_bytes`/`from_bytes`) and the functions that consume them.
//!
//! - [`Partition`] (`partition.rs`): the two-level mesh — horizontal bands, each cut into its
//!   own number of regions; unit `u` renders the `u`-th region in row-major order. Every pixel
//!   belongs to exactly one unit.
//! - [`mesh_shape`] (`mesh.rs`): how many bands and how many units per band, near-square regions
//!   (short frustum sides, so few bricks loaded by two units).
//! - [`Partition::uniform`]: the static split, equal pixel counts.
//! - [`CostGrid`], [`GridDims`] (`cost_grid.rs`): the per-pixel cost on a grid of
//!   `factor × factor`-pixel cells ([`DEFAULT_COST_FACTOR`] = 4).
//! - [`Sat`] (`sat.rs`): summed-area tables of costs, quantised to exact integers.
//! - [`cost_partition_full`] (`cost_partition.rs`): the cost-based partition from the table of
//!   the whole grid; lines on cell boundaries at equal cost shares.
//! - [`staged`] (`staged.rs`): the same partition in the two communication stages of Fig. 5,
//!   from per-unit tables of the previous frame's regions: only a column and a few rows of each
//!   unit's table travel. Equal to [`cost_partition_full`] bit for bit.
//! - [`performance_partition`] (`performance.rs`): the heuristic from the previous frame's
//!   render times that the paper compares against.
//! - [`Balancer`] (`balancer.rs`): `--balance cost|performance|static`.
//!
//! Invariants: every partition this crate makes covers every pixel exactly once, with monotone,
//! non-crossing split lines; the balancers never fail (bad arguments are contract violations and
//! panic); decoding untrusted bytes never panics, it returns a [`DecodeError`], and combining
//! payloads that do not fit together returns a [`StageError`].

pub mod balancer;
pub mod cost_grid;
pub mod cost_partition;
pub mod mesh;
pub mod partition;
pub mod performance;
pub mod sat;
mod split_lines;
pub mod staged;
mod wire;

pub use balancer::{Balancer, UnknownBalancer};
pub use cost_grid::{CostGrid, GridDims, GridError, DEFAULT_COST_FACTOR, MAX_CELLS};
pub use cost_partition::{cost_partition_full, RowSplits};
pub use mesh::mesh_shape;
pub use partition::{Partition, PartitionError};
pub use performance::{performance_partition, DEFAULT_DAMPING};
pub use sat::{quanta_to_cost, quantize_cost, Sat, COST_FRAC_BITS, MAX_CELL_QUANTA};
pub use staged::{
    cost_partition_staged, full_sat_bytes, partition_from_stage2, rows_from_stage1, stage1_payload, stage2_payload,
    Stage1, Stage2, StageError, StagedOutcome,
};
pub use wire::DecodeError;
