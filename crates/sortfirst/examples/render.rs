//! Renders a volume file or brick store with the `grey-ramp` transfer function from the
//! default view at 1024 × 1024 and writes a PNG: the same file as
//! `sortfirst render VOLUME --tf grey-ramp -o OUT.png`.
//!
//! `cargo run --release --example render -- VOLUME OUT.png`

use sortfirst::{Options, Renderer, TransferFunction};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let (Some(volume), Some(out), None) = (args.next(), args.next(), args.next()) else {
        return Err("usage: render VOLUME OUT.png".into());
    };
    let tf = TransferFunction::builtin("grey-ramp").ok_or("the built-in grey-ramp preset")?;
    let mut renderer = Renderer::open(&volume, tf, Options::default())?;
    let camera = renderer.default_camera();
    let image = renderer.render(&camera, 1024, 1024)?;
    image.save_png(&out)?;
    println!("wrote {}", out.display());
    Ok(())
}
