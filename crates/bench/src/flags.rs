//! Parsers of flag values that the `sortfirst` command line and its benchmarks share: image
//! sizes, memory sizes, lights, transfer functions by name or file, and the flags of
//! half-angle slicing.

use anyhow::{bail, Context, Result};
use clap::Args;
use sortfirst_scene::TransferFunction;
use sortfirst_shadows::{LightKind, ShadowParams};
use std::path::Path;

/// Parses `WxH` (a `--size`).
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) =
        s.split_once(['x', 'X']).with_context(|| format!("--size {s}: expected WIDTHxHEIGHT, e.g. 1024x1024"))?;
    let w: usize = w.trim().parse().with_context(|| format!("--size {s}: bad width"))?;
    let h: usize = h.trim().parse().with_context(|| format!("--size {s}: bad height"))?;
    if w == 0 || h == 0 || w > 32768 || h > 32768 {
        bail!("--size {s}: width and height must be between 1 and 32768");
    }
    Ok((w, h))
}

/// A `--unit-memory` value: a positive size such as 850MiB or 2GiB.
/// Three positive dimensions `X,Y,Z`.
pub fn parse_dims(s: &str) -> Result<[usize; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!("`{s}`: expected three numbers X,Y,Z"));
    }
    let mut dims = [0usize; 3];
    for (d, p) in dims.iter_mut().zip(parts) {
        *d = p.trim().parse().map_err(|_| format!("`{p}` is not a positive whole number"))?;
        if *d == 0 {
            return Err("every dimension must be at least 1".into());
        }
    }
    Ok(dims)
}

pub fn parse_memory(s: &str) -> Result<u64, String> {
    match sortfirst_volume::memory::parse_bytes(s) {
        Some(b) if b > 0 => Ok(b),
        _ => Err(format!("`{s}`: expected a size such as 850MiB or 2GiB")),
    }
}

/// A `--light`: `dir:X,Y,Z` (a directional light travelling along X,Y,Z) or `point:X,Y,Z`.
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

/// The `--light` text of a light (what [`parse_light`] reads back).
pub fn light_name(l: &LightKind) -> String {
    match l {
        LightKind::Directional { dir } => format!("dir:{},{},{}", dir[0], dir[1], dir[2]),
        LightKind::Point { position } => format!("point:{},{},{}", position[0], position[1], position[2]),
    }
}

/// A transfer function from a preset file (`--tf FILE [--preset NAME]`) or a built-in name.
pub fn transfer_function(tf: &str, preset: Option<&str>) -> Result<TransferFunction> {
    if let Some(p) = preset.filter(|p| *p != tf && !Path::new(tf).exists() && TransferFunction::builtin(tf).is_some()) {
        bail!("--preset {p}: --preset picks a preset inside a --tf file; `{tf}` is a built-in preset, not a file");
    }
    TransferFunction::from_name_or_file(tf, preset).with_context(|| format!("--tf {tf}"))
}

/// How half-angle slicing samples and lights the volume: the flags `--shadows` and
/// `bench shadows` share.
#[derive(Args, Clone, Debug)]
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
        ShadowParams {
            slice_spacing: self.slice_spacing,
            light_resolution: self.light_buffer,
            shadows: true,
            ..ShadowParams::default()
        }
    }
}
