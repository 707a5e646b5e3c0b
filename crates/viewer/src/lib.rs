//! The browser viewer: `sortfirst view VOLUME` serves a page that shows the volume rendered on
//! the server's units and streams new frames as the user orbits, zooms or changes the transfer
//! function (remote rendering, as ParaView Web and VTK's image delivery do: the server renders,
//! the browser only displays and interacts).
//!
//! - [`protocol`]: the messages (JSON requests, binary frames with a JSON header).
//! - [`render_loop`]: the one render thread, the views' newest requests taken in turn, frames
//!   reduced while interacting (JPEG) and full size when input stops (PNG, the bytes
//!   `sortfirst render` writes).
//! - [`server`]: axum, the page and its WebSocket behind a random token.

pub mod protocol;
pub mod render_loop;
pub mod server;

pub use protocol::{Hello, Histogram, TfChoice};
pub use render_loop::{Engine, Hub};
pub use server::{listen, start, Running, ViewerError};

use sortfirst::volume::{with_voxels, Scalar, Volume};
use sortfirst::Renderer;

/// Bins of the histogram a page draws its transfer function over.
pub const HISTOGRAM_BINS: usize = 256;

/// The histogram of `volume`'s samples in data units, over [`HISTOGRAM_BINS`] bins of its range.
pub fn histogram(volume: &Volume) -> Histogram {
    histogram_over(volume, volume.value_range())
}

/// The histogram of `volume`'s samples over [`HISTOGRAM_BINS`] bins of the stored range
/// `range` (which holds them): a coarse level of a store binned over the finest level's range.
pub fn histogram_over(volume: &Volume, range: [f32; 2]) -> Histogram {
    let [lo, hi] = range.map(f64::from);
    let scale = volume.value_scale();
    let mut bins = vec![0u64; HISTOGRAM_BINS];
    let width = (hi - lo).max(f64::MIN_POSITIVE);
    with_voxels!(volume.data(), |v| {
        for &x in v.iter() {
            let b = ((x.to_f32() as f64 - lo) / width * HISTOGRAM_BINS as f64) as usize;
            bins[b.min(HISTOGRAM_BINS - 1)] += 1;
        }
    });
    let (a, b) = (scale.to_data(lo), scale.to_data(hi));
    Histogram { range: [a.min(b), a.max(b)], bins: if a <= b { bins } else { bins.into_iter().rev().collect() } }
}

/// The most samples of a store's level read whole for its histogram.
pub const HISTOGRAM_SAMPLES: u64 = 1 << 24;

/// A brick store's histogram: of its finest level of at most `max_samples` samples
/// ([`HISTOGRAM_SAMPLES`] for the page; each coarser level's sample the mean of 2×2×2 of the one
/// above: the shape of the finest level's histogram, a little smoothed), binned over the finest
/// level's value range. Empty for a store of one level larger than that.
pub fn store_histogram(path: &std::path::Path, max_samples: u64) -> Result<Histogram, sortfirst::store::StoreError> {
    use sortfirst::store::BrickStore;
    let finest = BrickStore::open_level(path, 0, 0)?;
    let range = finest.value_range();
    let mut dims = finest.header().dims;
    for level in 0..finest.levels() {
        if dims.iter().map(|&d| d as u64).product::<u64>() <= max_samples {
            let store = if level == 0 { finest } else { BrickStore::open_level(path, level, 0)? };
            return Ok(histogram_over(&store.read_volume()?, range));
        }
        dims = sortfirst::store::pyramid::coarser_dims(dims);
    }
    Ok(Histogram { range: [0.0, 1.0], bins: Vec::new() })
}

/// The `hello` message of a viewer of `renderer`: the volume's `name`, its `histogram`, the
/// transfer function it starts with, and the units that render.
pub fn hello(renderer: &Renderer, name: &str, histogram: Histogram, tf: TfChoice) -> Hello {
    let o = renderer.options();
    Hello {
        kind: "hello".into(),
        volume: name.into(),
        dims: renderer.header().dims,
        default_camera: renderer.default_camera(),
        presets: serde_json::from_str(sortfirst::scene::tf::BUILTIN_PRESETS_JSON).expect("the built-in presets parse"),
        tf,
        histogram,
        units: o.units.count,
        cluster: o.units.backend.to_string(),
        distribution: o.distribution.name().into(),
        balance: match &o.distribution {
            sortfirst::Distribution::SortFirst(s) => Some(s.frame.balancer.to_string()),
            _ => None,
        },
    }
}
