//! Running frames on a cluster of render units from the command line: the shared flags
//! (`--units`, `--cluster`, `--balance`, `--network`, `--show-partition`; the units' memory
//! `--unit-memory`, `--cache`, `--precache`, `--loader-threads`; `--occlusion-culling`,
//! `--chunks`), the run itself, and the per-unit table of the stages.

use crate::pipeline::Switch;
use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use sortfirst::{CacheChoice, SortFirst, SortLastOptions, UnitMemory, Units};
use sortfirst_balance::{Balancer, DEFAULT_COST_FACTOR};
use sortfirst_bench::flags::parse_memory;
use sortfirst_cache::{CacheRecord, Policy};
use sortfirst_cluster::{Backend, FrameOptions, FrameReport};
use sortfirst_comm::stages::modelled_ms;
use sortfirst_comm::{NetworkChoice, NetworkModel, Stage};
use sortfirst_sortlast::CompositeMethod;
use sortfirst_volume::memory::human_bytes;

#[derive(Args, Clone)]
pub struct ClusterArgs {
    /// Render units sharing the screen (sort-first).
    #[arg(long)]
    pub units: Option<usize>,
    /// threads (units run concurrently), sequential (units take turns, each timed alone: a
    /// virtual cluster), or mpi (one unit per rank under mpirun; needs the `mpi` build).
    #[arg(long, value_enum, default_value = "threads")]
    pub cluster: Backend,
    /// cost (each pixel's predicted render work: samples to early termination, brick and
    /// macrocell segments, from a coarse march; staged SAT), ray-length (the paper's cost: the
    /// ray's length in non-empty bricks), performance (previous frame's unit times), or static
    /// (uniform mesh).
    #[arg(long, value_enum, default_value = "cost")]
    pub balance: Balancer,
    /// Pixels per cost cell along each axis (at least 1).
    #[arg(long, default_value_t = DEFAULT_COST_FACTOR, value_parser = parse_cost_factor)]
    pub cost_factor: usize,
    /// Network to price communication with (or the measured times).
    #[arg(long, value_enum, default_value = "gigabit")]
    pub network: Network,
    /// Draw the screen partition over the image.
    #[arg(long)]
    pub show_partition: bool,
    /// Each unit's memory budget for bricks (e.g. 850MiB, 2GiB): its resident bricks never
    /// exceed it, and a frame whose bricks do not fit streams them through it. Default: none
    /// for a volume in memory; for a brick store, the memory limit shared among the units. (A
    /// store also keeps up to 128 MiB of decoded chunks per process, outside the budgets.)
    #[arg(long, value_parser = parse_memory)]
    pub unit_memory: Option<u64>,
    /// lru (load bricks as they enter the frustum, evict the least recently used) or proximity
    /// (evict the farthest from the frustum's cone, precache the nearest).
    #[arg(long, value_enum, default_value = "proximity")]
    pub cache: CachePolicy,
    /// Proximity: most bricks loaded ahead per frame.
    #[arg(long, default_value_t = 8)]
    pub precache: usize,
    /// Background threads loading bricks while the unit renders (0: load on the unit's thread).
    #[arg(long, default_value_t = sortfirst_cache::DEFAULT_THREADS)]
    pub loader_threads: usize,
    /// Whole-brick occlusion culling: bricks behind finished rays are neither loaded nor
    /// rendered (never changes the image).
    #[arg(long, value_enum, default_value = "off")]
    pub occlusion_culling: Switch,
    /// Occlusion culling: chunks of slabs (front to back) tested, one test before each.
    #[arg(long, default_value_t = 6)]
    pub chunks: usize,
    /// sort-first (split the screen; the paper's system) or sort-last (a static k-d split of
    /// the bricks, partial images composited in visibility order: the baseline).
    #[arg(long, value_enum, default_value = "sort-first")]
    pub distribution: DistributionFlag,
    /// Sort-last compositing: direct-send or binary-swap (any number of units).
    #[arg(long, value_enum, default_value = "direct-send")]
    pub composite: CompositeMethod,
    /// Sort-last: run-length encode empty pixels on every transfer (as IceT does).
    #[arg(long)]
    pub rle: bool,
}

/// `--network`: a network model to price communication with, or the measured times.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Network {
    /// Gigabit Ethernet.
    #[value(alias = "gige", alias = "1g", alias = "ethernet")]
    Gigabit,
    /// SDR InfiniBand.
    #[value(alias = "sdr-infiniband", alias = "sdr-ib")]
    Sdr,
    /// DDR InfiniBand.
    #[value(alias = "ddr-infiniband", alias = "ddr-ib")]
    Ddr,
    /// The communication times measured on this machine.
    Measured,
}

impl Network {
    pub fn choice(self) -> NetworkChoice {
        match self {
            Network::Gigabit => NetworkChoice::Model(NetworkModel::gigabit()),
            Network::Sdr => NetworkChoice::Model(NetworkModel::sdr_infiniband()),
            Network::Ddr => NetworkChoice::Model(NetworkModel::ddr_infiniband()),
            Network::Measured => NetworkChoice::Measured,
        }
    }
}

/// `--cache`: what a unit's full cache evicts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CachePolicy {
    /// Load bricks as they enter the frustum, evict the least recently used.
    Lru,
    /// Evict the farthest from the frustum's cone, precache the nearest.
    Proximity,
}

/// `--distribution`: how units share the work.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DistributionFlag {
    /// Split the screen (the paper's system).
    SortFirst,
    /// A static k-d split of the bricks, partial images composited (the baseline).
    SortLast,
}

/// A `--cost-factor` value: pixels per cost cell, at least 1.
pub fn parse_cost_factor(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(f) if f >= 1 => Ok(f),
        _ => Err(format!(
            "`{s}`: expected a whole number of pixels per cost cell, at least 1 (default {DEFAULT_COST_FACTOR})"
        )),
    }
}

impl ClusterArgs {
    /// The number of units (`--units`, else `default`) checked for a `size` image on the chosen
    /// backend, with the loader threads each unit starts.
    pub fn unit_count(&self, default: usize, size: (usize, usize)) -> Result<usize> {
        let n = self.units.unwrap_or(default);
        sortfirst_cluster::check_units(self.cluster, n, size.0 * size.1)?;
        crate::pipeline::check_thread_count("--loader-threads", self.loader_threads)?;
        Ok(n)
    }

    /// Whether the flags ask for anything only units do (so a plain render runs on one unit).
    pub fn needs_units(&self) -> bool {
        self.units.is_some() || self.unit_memory.is_some() || self.occlusion_culling.is_on() || self.sort_last()
    }

    pub fn sort_last(&self) -> bool {
        self.distribution == DistributionFlag::SortLast
    }

    /// `n` units on the chosen backend.
    pub fn units(&self, n: usize) -> Units {
        Units::new(self.cluster, n)
    }

    /// The sort-first settings of the flags.
    pub fn sort_first(&self) -> Result<SortFirst> {
        if self.chunks == 0 {
            bail!("--chunks must be at least 1");
        }
        let frame = FrameOptions {
            balancer: self.balance,
            cost_factor: self.cost_factor,
            occlusion_chunks: (self.occlusion_culling.is_on()).then_some(self.chunks),
        };
        let policy = match self.cache {
            CachePolicy::Lru => Policy::Lru,
            CachePolicy::Proximity => Policy::Proximity { precache: self.precache },
        };
        let cache = CacheChoice {
            unit_memory: self.unit_memory,
            policy,
            loader_threads: self.loader_threads,
            ..CacheChoice::default()
        };
        Ok(SortFirst { frame, cache, show_partition: self.show_partition })
    }

    /// The brick budget of sort-last and shadowed units (`--unit-memory`, `--loader-threads`).
    pub fn unit_memory(&self) -> UnitMemory {
        UnitMemory { unit_memory: self.unit_memory, loader_threads: self.loader_threads }
    }

    /// The sort-last settings of the flags.
    pub fn sort_last_options(&self) -> SortLastOptions {
        SortLastOptions { method: self.composite, rle: self.rle }
    }
}

/// Whether this process shows results: always, except MPI ranks other than 0.
pub fn is_display_rank() -> bool {
    sortfirst_comm::mpi_rank_and_size().is_none_or(|(rank, _)| rank == 0)
}

/// Prints the per-unit table of one frame's stages.
pub fn print_unit_table(report: &FrameReport, network: &NetworkChoice) {
    println!(
        "{:>4} {:>22} {:>9} {:>9} {:>12} {:>10} {:>9} {:>9} {:>10} {:>9}",
        "unit",
        "region (x,y,w,h)",
        "bal ms",
        "bal B",
        "bricks",
        "loaded",
        "load ms",
        "render ms",
        "gather B",
        "gath ms"
    );
    for u in &report.units {
        println!(
            "{:>4} {:>22} {:>9.2} {:>9} {:>12} {:>10} {:>9.2} {:>9.1} {:>10} {:>9.2}",
            u.rank,
            format!("{},{},{},{}", u.region[0], u.region[1], u.region[2], u.region[3]),
            u.balance_ms,
            u.balance_stage1_bytes + u.balance_stage2_bytes,
            u.bricks_needed,
            format!("{} ({})", u.bricks_loaded, sortfirst_volume::memory::human_bytes(u.bytes_loaded)),
            u.load_ms,
            u.render_ms,
            u.gather_bytes,
            u.gather_ms
        );
    }
    print_cache_lines(report);
    let (slow, fast) = report.render_spread();
    let moved: usize = report.units.iter().map(|u| u.balance_stage1_bytes + u.balance_stage2_bytes).sum();
    print!(
        "frame {}: {:.1} ms measured at the display unit; render slowest {slow:.1} ms, fastest {fast:.1} ms",
        report.frame, report.wall_ms
    );
    if report.full_sat_bytes > 0 {
        print!("; balancing moved {moved} B (the whole SAT: {} B)", report.full_sat_bytes);
    }
    println!();
    print_modelled(&report.stages(), network);
}

/// The frame time of `stages` on the network of `--network`, stage by stage (nothing for
/// `measured`).
pub fn print_modelled(stages: &[Stage], network: &NetworkChoice) {
    let Some(net) = network.model() else { return };
    let parts: Vec<String> = stages.iter().map(|s| format!("{} {:.2} ms", s.name, s.modelled_ms(net))).collect();
    println!("modelled on {}: frame {:.1} ms ({})", net.name, modelled_ms(stages, net), parts.join(", "));
}

/// The units' caches and occlusion culling, where they ran.
fn print_cache_lines(report: &FrameReport) {
    for u in &report.units {
        let mut line = String::new();
        if let Some(c) = &u.cache {
            line += &cache_line(c);
        }
        if u.chunks > 1 {
            line += &format!(
                "{}occlusion: {} bricks culled in {} chunks ({} loads skipped)",
                if line.is_empty() { "" } else { "; " },
                u.bricks_culled,
                u.chunks,
                u.loads_skipped
            );
        }
        if !line.is_empty() {
            println!("{:>4} {line}", u.rank);
        }
    }
}

/// A unit's cache in one frame, in a line: hits and loads, load and wait times, the high-water
/// mark against the budget, and whether its bricks streamed through it.
pub fn cache_line(c: &CacheRecord) -> String {
    let mut line = format!(
        "cache {} hits, {} misses, {} precached, {} evicted; loads {:.1} ms on the loader threads, the unit waited \
         {:.1} ms; high water {} of {}",
        c.hits,
        c.misses,
        c.precached,
        c.evictions,
        c.load_ms,
        c.wait_ms,
        human_bytes(c.high_water_bytes as u64),
        human_bytes(c.budget_bytes as u64)
    );
    if c.streamed && c.groups == 0 {
        line += "; STREAMED (the frame's bricks exceed the budget): taken and released as the slices passed";
    } else if c.streamed {
        line += &format!("; STREAMED (the frame's bricks exceed the budget) in {} passes", c.groups);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::ClusterArgs;
    use clap::Parser;
    use sortfirst_bench::runs::{sort_first, sort_first_flags};

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        cluster: ClusterArgs,
    }

    /// The benchmarks' sort-first units are what `sortfirst render` runs with the flags their
    /// reports name, the command line's defaults included.
    #[test]
    fn bench_sort_first_is_the_command_line_of_its_flags() {
        for (chunks, unit_memory) in [(1, None), (2, None), (6, Some(1 << 20)), (1, Some(12345))] {
            let typed = sort_first(chunks, unit_memory);
            let flags = sort_first_flags(&typed);
            let argv = std::iter::once("render").chain(flags.split(' '));
            let parsed = Flags::try_parse_from(argv).unwrap_or_else(|e| panic!("{flags}: {e}")).cluster;
            assert_eq!(parsed.cluster, sortfirst::Backend::Sequential, "{flags}");
            assert_eq!(parsed.sort_first().unwrap(), typed, "{flags}");
        }
    }
}
