//! Converts a generated volume into a brick store (bricked Zarr v3) in a temporary directory,
//! then renders it on 4 sort-first units that each hold at most 256 KiB of bricks: the units
//! read bricks as their frusta need them, through their caches. The image equals the one of
//! the volume in memory.
//!
//! `cargo run --release --example store [-- OUT.png]`

use sortfirst::store::{convert_volume, Codec};
use sortfirst::volume::generate::{generate, GeneratorKind};
use sortfirst::volume::ScalarType;
use sortfirst::{CacheChoice, Distribution, Options, Renderer, Report, SortFirst, TransferFunction};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let volume = generate(GeneratorKind::SheppLogan, [128, 128, 96], ScalarType::U8)?;
    let dir = tempfile::tempdir()?;
    let store = dir.path().join("phantom.zarr");
    let summary = convert_volume(&volume, &store, sortfirst::DEFAULT_BRICK_SIZE, Codec::default(), &mut |_, _| {})?;
    println!("wrote {} ({} bricks)", store.display(), summary.n_bricks);
    let tf = TransferFunction::builtin("ct-skin").ok_or("the built-in ct-skin preset")?;
    let mut options = Options::sort_first(4);
    let cache = CacheChoice { unit_memory: Some(256 << 10), ..CacheChoice::default() };
    options.distribution = Distribution::SortFirst(SortFirst { cache, ..SortFirst::default() });
    let mut from_store = Renderer::open(&store, tf.clone(), options)?;
    let camera = from_store.default_camera();
    let image = from_store.render(&camera, 512, 512)?;
    if let Some(Report::SortFirst(report)) = from_store.last_report() {
        for u in &report.units {
            let c = u.cache.unwrap_or_default();
            println!(
                "unit {}: {} bricks loaded ({} B), high water {} B",
                u.rank, u.bricks_loaded, u.bytes_loaded, c.high_water_bytes
            );
        }
    }
    let in_memory = Renderer::from_volume(&volume, tf, Options::default())?.render(&camera, 512, 512)?;
    if image != in_memory {
        return Err("the store rendered another image than the volume in memory".into());
    }
    println!("the store on 4 units within 256 KiB each = the volume in memory, bit for bit");
    if let Some(out) = std::env::args_os().nth(1) {
        image.save_png(out)?;
    }
    Ok(())
}
