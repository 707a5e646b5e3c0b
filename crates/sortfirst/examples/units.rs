//! Renders a generated Shepp–Logan phantom on one process and on 4 sort-first units (threads
//! of this process, cost-balanced), checks that the images are the same bit for bit, and
//! prints what each unit did.
//!
//! `cargo run --release --example units [-- OUT.png]`

use sortfirst::volume::generate::{generate, GeneratorKind};
use sortfirst::volume::ScalarType;
use sortfirst::{Options, Renderer, Report, TransferFunction};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let volume = generate(GeneratorKind::SheppLogan, [128, 128, 128], ScalarType::U8)?;
    let tf = TransferFunction::builtin("ct-bone").ok_or("the built-in ct-bone preset")?;
    let mut one = Renderer::from_volume(&volume, tf.clone(), Options::default())?;
    let mut four = Renderer::from_volume(&volume, tf, Options::sort_first(4))?;
    let camera = one.default_camera();
    let (w, h) = (512, 384);
    let single = one.render(&camera, w, h)?;
    let split = four.render(&camera, w, h)?;
    if single != split {
        return Err("4 sort-first units gave another image than one process".into());
    }
    if let Some(Report::SortFirst(report)) = four.last_report() {
        for u in &report.units {
            let [x, y, rw, rh] = u.region;
            println!(
                "unit {}: region {rw}x{rh} at ({x}, {y}), {} bricks, render {:.1} ms",
                u.rank, u.bricks_needed, u.render_ms
            );
        }
    }
    println!("4 sort-first units = one process, bit for bit ({w}x{h})");
    if let Some(out) = std::env::args_os().nth(1) {
        split.save_png(out)?;
    }
    Ok(())
}
