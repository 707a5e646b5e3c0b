//! Stage 1 of a frame: the new screen partition, computed by all units together.
//!
//! Cost-based (§4.3, Fig. 5): each unit estimates the per-pixel cost of its *current* region
//! only, on a grid reduced by `cost_factor` (`cost`: the predicted work of each cell's ray,
//! marched coarsely through the bricks the unit holds; `ray-length`: the paper's ray length
//! inside non-empty bricks), and builds its summed-area table; an all-gather of each unit's last SAT column places the horizontal
//! split lines, a second all-gather of the SAT rows at the new bands' edges places each band's
//! vertical split lines. The arithmetic is exact (integer SATs), so every unit computes the
//! same partition and no broadcast is needed. Performance-based: an all-gather of the previous
//! frame's render times moves the split lines (Equalizer's load equalizer, the paper's
//! baseline). Static: the uniform mesh.

use crate::error::ClusterError;
use crate::frame::Scene;
use sortfirst_balance::{
    full_sat_bytes, mesh_shape, partition_from_stage2, performance_partition, rows_from_stage1, stage1_payload,
    stage2_payload, Balancer, GridDims, Partition, Sat, Stage1, Stage2, DEFAULT_DAMPING,
};
use sortfirst_comm::Communicator;
use sortfirst_render::cost::{cell_costs, CostView};
use sortfirst_scene::camera::CameraFrame;
use sortfirst_volume::BrickSource;

/// What the balancing stage moved and computed, for one unit.
#[derive(Clone, Copy, Debug, Default)]
pub struct BalanceTraffic {
    /// Bytes this unit contributed to each all-gather round (stage 1, stage 2).
    pub stage1_bytes: usize,
    pub stage2_bytes: usize,
    /// Bytes gathering the whole SAT would move (cost balancing only).
    pub full_sat_bytes: usize,
}

/// Computes the partition for this frame from the previous one; `held` is what the unit holds
/// now (the predicted cost marches through it).
#[allow(clippy::too_many_arguments)]
pub fn balance(
    comm: &dyn Communicator,
    scene: &Scene,
    held: &dyn BrickSource,
    frame: &CameraFrame,
    balancer: Balancer,
    cost_factor: usize,
    prev: &Partition,
    last_render_s: f64,
) -> Result<(Partition, BalanceTraffic), ClusterError> {
    let (w, h) = (scene.width, scene.height);
    let shape = mesh_shape(comm.size(), w, h);
    match balancer {
        Balancer::Static => Ok((Partition::uniform(w, h, &shape), BalanceTraffic::default())),
        Balancer::Performance => {
            let all = comm.all_gather(&last_render_s.to_le_bytes())?;
            let times: Vec<f64> = all
                .iter()
                .map(|b| b.as_slice().try_into().map(f64::from_le_bytes))
                .collect::<Result<_, _>>()
                .map_err(|_| ClusterError::Config("a unit sent a malformed render time".into()))?;
            let p = performance_partition(prev, &times, w, h, &shape, DEFAULT_DAMPING);
            Ok((p, BalanceTraffic { stage1_bytes: 8, ..Default::default() }))
        }
        Balancer::Cost | Balancer::RayLength => {
            let dims = GridDims::new(w, h, cost_factor)?;
            let cells = dims.cells_of(prev.region(comm.rank()));
            let (vis, cls) = (scene.visibility, scene.classifier);
            let costs = match balancer {
                Balancer::Cost => {
                    let params = &scene.params;
                    CostView { source: held, vis, cls, params, frame, factor: cost_factor }.predicted(cells)
                }
                _ => cell_costs(scene.volume, vis, frame, cost_factor, cells),
            };
            let sat = Sat::new(&costs, cells.width, cells.height);
            let p1 = stage1_payload(&sat, cells).to_bytes();
            let s1: Vec<Stage1> =
                comm.all_gather(&p1)?.iter().map(|b| Stage1::from_bytes(b)).collect::<Result<_, _>>()?;
            let rows = rows_from_stage1(&s1, dims, &shape)?;
            let p2 = stage2_payload(&sat, cells, &rows).to_bytes();
            let s2: Vec<Stage2> =
                comm.all_gather(&p2)?.iter().map(|b| Stage2::from_bytes(b)).collect::<Result<_, _>>()?;
            let partition = partition_from_stage2(&s2, &rows, dims, &shape)?;
            let traffic =
                BalanceTraffic { stage1_bytes: p1.len(), stage2_bytes: p2.len(), full_sat_bytes: full_sat_bytes(dims) };
            Ok((partition, traffic))
        }
    }
}
