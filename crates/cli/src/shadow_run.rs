//! Shadowed frames on the command line (`--shadows`, `--light`, ...): half-angle slicing on
//! one unit, or on the hybrid light-space partition of `--units N`.

use clap::Args;
use sortfirst::{ShadowReport, Shadows, UnitMemory};
use sortfirst_shadows::{HybridParams, LightKind, ShadowParams};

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
    /// The light and slicing of the flags; `cost_factor`: light texels per cost cell.
    pub fn shadows(&self, cost_factor: usize) -> Shadows {
        Shadows {
            light: self.light,
            light_color: self.light_color,
            light_intensity: self.light_intensity,
            ambient: self.slicing.ambient,
            params: self.slicing.params(),
            hybrid: HybridParams { cost_factor, piece_weight: self.piece_weight },
            memory: UnitMemory::default(),
        }
    }
}

/// Prints the units of a shadowed frame.
pub fn print_shadow_table(f: &ShadowReport) {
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
    for u in &f.units {
        if let Some(c) = &u.cache {
            println!("{:>4} {}", u.rank, crate::cluster_run::cache_line(c));
        }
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
