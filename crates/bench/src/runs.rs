//! How the benchmarks run frames on units: through [`sortfirst::run_frames`], on the
//! sequential virtual cluster (each unit timed alone with the whole machine), configured with
//! the library's types.

use anyhow::{bail, Result};
use sortfirst::{
    run_frames, Backend, CacheChoice, Distribution, FrameOptions, Prepared, Report, RgbaImage, Shadows, SortFirst,
    Units, View,
};
use sortfirst_balance::Balancer;
use sortfirst_cluster::FrameReport;
use sortfirst_comm::NetworkModel;
use sortfirst_scene::Camera;
use sortfirst_shadows::UnitStats;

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

/// One shadowed frame timed on N sequential units (the measurements of the paper's Fig. 12).
pub struct ShadowTiming {
    /// Mean and largest unit render time (ms).
    pub avg_render_ms: f64,
    pub max_render_ms: f64,
    /// The modelled frame on the benchmark's network: the sum of its stages.
    pub frame_ms: f64,
    /// Brick pieces rendered by all units, and by the unit with the most.
    pub total_pieces: usize,
    pub max_pieces: usize,
    /// Every unit's record, in rank order.
    pub units: Vec<UnitStats>,
    /// The frame as the display unit assembled it.
    pub image: RgbaImage,
}

/// Renders `camera` with `shadows` at `width` × `height` on `n` sequential units and times it.
pub fn time_shadowed(
    prep: &Prepared,
    camera: &Camera,
    (width, height): (usize, usize),
    shadows: &Shadows,
    n: usize,
    network: &NetworkModel,
) -> Result<ShadowTiming> {
    let mut out = None;
    let distribution = Distribution::Shadows(*shadows);
    run_frames(prep, &View::new(width, height), std::slice::from_ref(camera), &distribution, sequential(n), |f| {
        out = Some((f.rgba, f.report));
        Ok(())
    })?;
    let Some((pixels, report)) = out else { bail!("the shadowed frame on {n} units gave no image") };
    let frame_ms = report.modelled_ms(network);
    let Report::Shadows(report) = report else { bail!("a shadowed frame came back as another distribution's") };
    let units = report.units;
    let renders = units.iter().map(|u| u.render_ms);
    Ok(ShadowTiming {
        avg_render_ms: renders.clone().sum::<f64>() / units.len().max(1) as f64,
        max_render_ms: renders.fold(0.0, f64::max),
        frame_ms,
        total_pieces: units.iter().map(|u| u.pieces).sum(),
        max_pieces: units.iter().map(|u| u.pieces).max().unwrap_or(0),
        units,
        image: RgbaImage { width, height, pixels },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst::{PrepareOptions, Prepared};
    use sortfirst_shadows::{HybridParams, ShadowParams};
    use sortfirst_volume::generate::{generate, GeneratorKind};
    use sortfirst_volume::ScalarType;

    /// The shadow benchmark's timing runs and reports consistent times.
    #[test]
    fn time_shadowed_reports_render_and_frame_times() {
        let vol = generate(GeneratorKind::Shells, [24, 24, 24], ScalarType::U8).unwrap();
        let tf = sortfirst::TransferFunction::builtin("ct-bone").unwrap();
        let prep: Prepared =
            sortfirst::prepare::prepare(&vol, &tf, &PrepareOptions { brick_size: 8, ..Default::default() }).unwrap();
        let camera = sortfirst::prepare::default_camera(prep.world_bounds());
        for w in [0.0, 20.0] {
            let shadows = Shadows {
                light: Some(sortfirst_shadows::LightKind::Directional { dir: [0.2, 0.3, -1.0] }),
                params: ShadowParams {
                    light_resolution: 32,
                    slice_spacing: Some(1.0),
                    shadows: true,
                    ..ShadowParams::default()
                },
                hybrid: HybridParams { piece_weight: w, ..HybridParams::default() },
                ..Shadows::default()
            };
            let t = time_shadowed(&prep, &camera, (24, 24), &shadows, 3, &NetworkModel::gigabit()).unwrap();
            assert_eq!(t.units.len(), 3);
            assert!(t.avg_render_ms <= t.max_render_ms && t.max_render_ms <= t.frame_ms);
            assert_eq!(t.total_pieces, t.units.iter().map(|u| u.pieces).sum::<usize>());
            assert_eq!((t.image.width, t.image.height), (24, 24));
        }
    }
}
