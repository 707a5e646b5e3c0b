//! Shadowed frames on the command line (`--shadows`, `--light`, ...): half-angle slicing on
//! one unit, or on the hybrid light-space partition of `--units N`.

use clap::Args;
use sortfirst::{ShadowReport, Shadows, UnitMemory};
use sortfirst_bench::flags::{parse_light, SliceArgs};
use sortfirst_comm::NetworkChoice;
use sortfirst_shadows::{HybridParams, LightKind};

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
pub fn print_shadow_table(f: &ShadowReport, network: &NetworkChoice) {
    println!(
        "{:>4} {:>22} {:>7} {:>9} {:>10} {:>9} {:>12}",
        "unit", "light region", "pieces", "bal ms", "render ms", "comp ms", "comp bytes"
    );
    for u in &f.units {
        let r = u.light_region;
        println!(
            "{:>4} {:>22} {:>7} {:>9.2} {:>10.1} {:>9.1} {:>12}",
            u.rank,
            format!("{},{},{},{}", r.x0, r.y0, r.width, r.height),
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
            u.slicing.slices,
            if u.slicing.back_to_front { "back to front: light behind the volume" } else { "front to back" },
            u.slicing.eye_samples as f64 / 1e6
        );
    }
    crate::cluster_run::print_modelled(&sortfirst_shadows::frame_stages(&f.units), network);
}
