//! Timing N units of the hybrid shadowed renderer (the measurements of the paper's Fig. 12:
//! average and maximum unit render time and the total frame time), for a benchmark to call
//! with and without the per-piece cost term.
//!
//! The units run on `run_sequential`, one at a time, so each unit's render time is its own
//! with the whole machine; communication is priced with a [`NetworkModel`], since waiting for
//! the other units' turns is not a cost of the cluster being modelled.

use crate::hybrid::{frame_stages, render_shadowed_unit, HybridParams, UnitStats};
use crate::single::ShadowParams;
use crate::{Light, ShadowError};
use sortfirst_comm::{run_sequential, stages, CommError, Communicator, NetworkModel};
use sortfirst_render::{Classifier, Image, Visibility};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;

/// One timed frame on N units.
#[derive(Clone, Debug)]
pub struct UnitTiming {
    pub n_units: usize,
    pub piece_weight: f32,
    pub avg_render_ms: f64,
    pub max_render_ms: f64,
    /// The modelled frame over `network`: the sum of its stages
    /// ([`frame_stages`](crate::hybrid::frame_stages)).
    pub frame_ms: f64,
    pub total_pieces: usize,
    pub max_pieces: usize,
    pub units: Vec<UnitStats>,
    pub image: Image,
}

/// Renders one shadowed frame on `n_units` sequential units and times it (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn time_units<S: BrickSource + ?Sized>(
    source: &S,
    vis: &Visibility,
    cls: &Classifier,
    frame: &CameraFrame,
    light: &Light,
    params: &ShadowParams,
    n_units: usize,
    hybrid: &HybridParams,
    network: &NetworkModel,
) -> Result<UnitTiming, ShadowError> {
    let outcomes = run_sequential(n_units, |comm: &dyn Communicator| {
        render_shadowed_unit(comm, source, vis, cls, frame, light, params, hybrid)
    });
    let mut units = Vec::with_capacity(n_units);
    let mut image = None;
    for o in outcomes {
        let f = o.result.map_err(|e| CommError::PeerFailed { rank: o.rank, message: e.to_string() })?;
        image = image.or(f.image);
        units.push(f.stats);
    }
    let image = image.ok_or_else(|| ShadowError::BadParams { field: "units", message: "no unit ran".into() })?;
    let max = |f: &dyn Fn(&UnitStats) -> f64| units.iter().map(f).fold(0.0, f64::max);
    let max_render_ms = max(&|u| u.render_ms);
    let frame_ms = stages::modelled_ms(&frame_stages(&units), network);
    Ok(UnitTiming {
        n_units,
        piece_weight: hybrid.piece_weight,
        avg_render_ms: units.iter().map(|u| u.render_ms).sum::<f64>() / n_units as f64,
        max_render_ms,
        frame_ms,
        total_pieces: units.iter().map(|u| u.pieces).sum(),
        max_pieces: units.iter().map(|u| u.pieces).max().unwrap_or(0),
        units,
        image,
    })
}
