//! Shadowed frames from the command line (`--shadows`, `--light`, ...): half-angle slicing on
//! one unit, or on the hybrid light-space partition of `--units N`.

use crate::cluster_run::ClusterArgs;
use crate::pipeline::{check_frame_memory, Prepared};
use anyhow::{Context, Result};
use clap::Args;
use glam::Vec3;
use serde::{Deserialize, Serialize};
use sortfirst_cluster::{run_units, ClusterError};
use sortfirst_render::Image;
use sortfirst_scene::Camera;
use sortfirst_shadows::{
    render_shadowed_unit, shadow_frame_bytes, HybridParams, Light, LightKind, ShadowError, ShadowParams, UnitStats,
};
use std::sync::Mutex;

#[derive(Args, Clone)]
pub struct ShadowArgs {
    /// Volumetric shadows by half-angle slicing (instead of ray casting).
    #[arg(long)]
    pub shadows: bool,
    /// dir:X,Y,Z (a directional light travelling along X,Y,Z) or point:X,Y,Z (a point light
    /// at X,Y,Z in world units, outside the volume). Default: a directional light from above
    /// the camera's left shoulder, moving with the camera.
    #[arg(long, value_parser = parse_light)]
    pub light: Option<LightKind>,
    /// Light colour r,g,b in [0, 1].
    #[arg(long, value_parser = crate::pipeline::parse_rgb, default_value = "1,1,1")]
    pub light_color: [f32; 3],
    #[arg(long, default_value_t = 1.0)]
    pub light_intensity: f32,
    #[command(flatten)]
    pub slicing: SliceArgs,
    /// On units: the cost of each brick piece a light-space cell adds, beside its ray length
    /// (0: the paper's cost, ray length only).
    #[arg(long, default_value_t = 0.0)]
    pub piece_weight: f32,
}

pub fn parse_light(s: &str) -> Result<LightKind, String> {
    let (kind, v) = s.split_once(':').ok_or_else(|| format!("`{s}`: expected dir:X,Y,Z or point:X,Y,Z"))?;
    let v: Vec<f32> = v
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{s}`: the coordinates must be numbers: dir:X,Y,Z or point:X,Y,Z"))?;
    let [x, y, z] = v[..] else { return Err(format!("`{s}`: expected three coordinates: dir:X,Y,Z or point:X,Y,Z")) };
    match kind {
        "dir" | "direction" => Ok(LightKind::Directional { dir: [x, y, z] }),
        "point" | "pos" | "position" => Ok(LightKind::Point { position: [x, y, z] }),
        _ => Err(format!("`{kind}`: expected dir:X,Y,Z or point:X,Y,Z")),
    }
}

/// How half-angle slicing samples and lights the volume: the flags `--shadows` and
/// `bench shadows` share.
#[derive(Args, Clone)]
pub struct SliceArgs {
    /// Light every sample receives, shadowed or not.
    #[arg(long, default_value_t = 0.15)]
    pub ambient: f32,
    /// World distance between slices (default: the sample distance, half a voxel).
    #[arg(long)]
    pub slice_spacing: Option<f32>,
    /// Texels per side of the light buffer.
    #[arg(long, default_value_t = 512)]
    pub light_buffer: usize,
}

impl SliceArgs {
    /// The slicer's parameters, shadows on.
    pub fn params(&self) -> ShadowParams {
        ShadowParams { slice_spacing: self.slice_spacing, light_resolution: self.light_buffer, shadows: true }
    }
}

impl ShadowArgs {
    /// The light of a frame seen by `camera`.
    fn light(&self, camera: &Camera) -> Light {
        let kind = self.light.unwrap_or_else(|| {
            let f = camera.frame(1, 1);
            let dir: Vec3 = (f.forward - 0.6 * f.up + 0.5 * f.right).normalize();
            LightKind::Directional { dir: dir.into() }
        });
        Light { kind, color: self.light_color, intensity: self.light_intensity, ambient: self.slicing.ambient }
    }
}

/// One shadowed frame at the display unit: the image and every unit's record.
pub struct ShadowFrame {
    pub index: usize,
    pub image: Image,
    pub units: Vec<UnitRecord>,
}

/// What a unit of a shadowed frame reports to the display unit.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct UnitRecord {
    pub rank: usize,
    /// Its light-buffer region: x0, y0, width, height.
    pub light_region: [usize; 4],
    pub pieces: usize,
    pub slices: usize,
    pub back_to_front: bool,
    pub eye_samples: u64,
    pub balance_ms: f64,
    pub render_ms: f64,
    pub composite_ms: f64,
    pub composite_bytes_sent: u64,
}

impl From<&UnitStats> for UnitRecord {
    fn from(u: &UnitStats) -> Self {
        let r = u.light_region;
        UnitRecord {
            rank: u.rank,
            light_region: [r.x0, r.y0, r.width, r.height],
            pieces: u.pieces,
            slices: u.slicing.slices,
            back_to_front: u.slicing.back_to_front,
            eye_samples: u.slicing.eye_samples,
            balance_ms: u.balance_ms,
            render_ms: u.render_ms,
            composite_ms: u.composite_ms,
            composite_bytes_sent: u.composite_bytes_sent,
        }
    }
}

/// Renders `cameras` with shadows on `n` units of `--cluster` (the hybrid partition; one unit is
/// the plain single-unit renderer); `sink` receives each frame at the display unit. `prep`
/// holds the volume in memory ([`crate::pipeline::open_in_memory`]).
pub fn run_shadowed(
    prep: &Prepared,
    (width, height): (usize, usize),
    cameras: &[Camera],
    args: &ShadowArgs,
    cluster: &ClusterArgs,
    n: usize,
    sink: impl FnMut(ShadowFrame) -> Result<()> + Send,
) -> Result<()> {
    let hybrid = HybridParams { piece_weight: args.piece_weight, ..HybridParams::default() };
    let params = args.slicing.params();
    let bytes = shadow_frame_bytes(width, height, cluster.units_here(n), params.light_resolution);
    check_frame_memory((width, height), n, "shadows", bytes)?;
    let sink = Mutex::new(sink);
    run_units(cluster.cluster, n, |comm| {
        for (index, cam) in cameras.iter().enumerate() {
            let frame = cam.frame(width, height);
            let light = args.light(cam);
            let out = render_shadowed_unit(
                comm,
                prep.bricked(),
                &prep.visibility,
                &prep.classifier,
                &frame,
                &light,
                &params,
                &hybrid,
            )
            .map_err(shadow_error)?;
            let records =
                comm.gather(&serde_json::to_vec(&UnitRecord::from(&out.stats)).expect("stats serialise"), 0)?;
            if let (Some(image), Some(records)) = (out.image, records) {
                let units = records
                    .iter()
                    .map(|r| serde_json::from_slice(r))
                    .collect::<Result<Vec<UnitRecord>, _>>()
                    .map_err(|e| ClusterError::Config(format!("a unit sent malformed statistics: {e}")))?;
                let mut sink = sink.lock().expect("sink lock");
                (*sink)(ShadowFrame { index, image, units }).map_err(|e| ClusterError::Sink(format!("{e:#}")))?;
            }
        }
        Ok(())
    })
    .with_context(|| format!("shadowed frames on {n} units ({} backend)", cluster.cluster))
}

fn shadow_error(e: ShadowError) -> ClusterError {
    match e {
        ShadowError::Comm(c) => ClusterError::Comm(c),
        e => ClusterError::Config(format!("shadowed frame: {e}")),
    }
}

/// Prints the units of a shadowed frame.
pub fn print_shadow_table(f: &ShadowFrame) {
    println!(
        "{:>4} {:>22} {:>7} {:>9} {:>10} {:>9} {:>12}",
        "unit", "light region", "pieces", "bal ms", "render ms", "comp ms", "comp bytes"
    );
    for u in &f.units {
        let r = u.light_region;
        println!(
            "{:>4} {:>22} {:>7} {:>9.2} {:>10.1} {:>9.1} {:>12}",
            u.rank,
            format!("{},{},{},{}", r[0], r[1], r[2], r[3]),
            u.pieces,
            u.balance_ms,
            u.render_ms,
            u.composite_ms,
            u.composite_bytes_sent
        );
    }
    if let Some(u) = f.units.first() {
        println!(
            "{} slices ({}), {:.1} M eye samples on unit 0",
            u.slices,
            if u.back_to_front { "back to front: light behind the volume" } else { "front to back" },
            u.eye_samples as f64 / 1e6
        );
    }
}
