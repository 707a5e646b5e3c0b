//! How the benchmarks run frames on units: through [`sortfirst::run_frames`], on the
//! sequential virtual cluster (each unit timed alone with the whole machine), configured with
//! the library's types.

use anyhow::{bail, Result};
use sortfirst::{
    run_frames, Backend, CacheChoice, Distribution, FrameOptions, Prepared, Report, SortFirst, Units, View,
};
use sortfirst_balance::Balancer;
use sortfirst_cluster::FrameReport;
use sortfirst_scene::Camera;

/// `n` units of the sequential virtual cluster.
pub fn sequential(n: usize) -> Units {
    Units::new(Backend::Sequential, n)
}

/// Cost-balanced sort-first units with `chunks` chunks of occlusion culling (1: off) and, with
/// `unit_memory`, a proximity cache of that many bytes each; the command line's defaults for
/// the rest (`sortfirst render --units N --balance cost [--occlusion-culling on --chunks C]
/// [--unit-memory B]`).
pub fn sort_first(chunks: usize, unit_memory: Option<u64>) -> SortFirst {
    SortFirst {
        frame: FrameOptions {
            balancer: Balancer::Cost,
            occlusion_chunks: (chunks > 1).then_some(chunks),
            ..Default::default()
        },
        cache: CacheChoice { unit_memory, ..CacheChoice::default() },
        show_partition: false,
    }
}

/// The `sortfirst render` flags that run `sort_first` on the sequential virtual cluster (for
/// the reports).
pub fn sort_first_flags(sort_first: &SortFirst) -> String {
    let mut f = format!("--cluster {} --balance {}", Backend::Sequential, sort_first.frame.balancer);
    if let Some(c) = sort_first.frame.occlusion_chunks {
        f += &format!(" --occlusion-culling on --chunks {c}");
    }
    if let Some(b) = sort_first.cache.unit_memory {
        f += &format!(" --unit-memory {b}B");
    }
    f
}

/// Frames of `cameras` by `distribution` on `units`: what `pick` takes of each report at the
/// display unit.
pub fn reports<T: Send>(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    distribution: &Distribution,
    units: Units,
    pick: fn(Report) -> Option<T>,
) -> Result<Vec<T>> {
    let mut reports = Vec::with_capacity(cameras.len());
    run_frames(prep, view, cameras, distribution, units, |frame| {
        reports.extend(pick(frame.report));
        Ok(())
    })?;
    Ok(reports)
}

/// Sort-first frames of `cameras` on `units`; the display unit's reports.
pub fn sort_first_reports(
    prep: &Prepared,
    view: &View,
    cameras: &[Camera],
    sort_first: SortFirst,
    units: Units,
) -> Result<Vec<FrameReport>> {
    let pick = |r| match r {
        Report::SortFirst(r) => Some(r),
        _ => None,
    };
    reports(prep, view, cameras, &Distribution::SortFirst(sort_first), units, pick)
}

/// Checks a list of unit counts.
pub fn check_units(units: &[usize], flag: &str) -> Result<()> {
    if units.is_empty() || units.iter().any(|&n| n == 0 || n > 1024) {
        bail!("{flag}: give unit counts between 1 and 1024, e.g. 1,2,4,8");
    }
    Ok(())
}
