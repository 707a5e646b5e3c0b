//! One render thread for every open view: each view holds at most one request (the newest:
//! a newer one replaces one not yet started, so stale views are never rendered), and the
//! thread takes the views with a request in turn, so several tabs share the units fairly.
//! A view that closes leaves the hub; a frame finished for it afterwards goes nowhere.

use crate::protocol::{encode_frame, FrameHeader, Quality, RenderRequest, UnitReport};
use serde::{Deserialize, Serialize};
use sortfirst::render::Clip;
use sortfirst::volume::error::chain;
use sortfirst::{
    encode_png_rgb, rgb_of, CommError, Communicator, Distribution, Frame, Host, RenderParams, Renderer, Report,
    Shading, Shadows, SortFirst, TransferFunction,
};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Condvar, Mutex};
use std::time::Instant;
use tokio::sync::mpsc::UnboundedSender;

/// What the render thread sends a view.
#[derive(Debug)]
pub enum Outgoing {
    /// A binary frame message ([`encode_frame`]).
    Frame(Vec<u8>),
    /// A request that could not be rendered, and why.
    Error(String),
}

/// The views and their pending requests.
#[derive(Default)]
pub struct Hub {
    state: Mutex<HubState>,
    wake: Condvar,
}

#[derive(Default)]
struct HubState {
    views: BTreeMap<u64, Slot>,
    next_id: u64,
    /// The view served last: the next turn goes to the first view after it with a request.
    last_served: u64,
    closed: bool,
}

struct Slot {
    pending: Option<RenderRequest>,
    out: UnboundedSender<Outgoing>,
}

impl Hub {
    /// A new view whose frames go to `out`; its id.
    pub fn join(&self, out: UnboundedSender<Outgoing>) -> u64 {
        let mut s = self.lock();
        s.next_id += 1;
        let id = s.next_id;
        s.views.insert(id, Slot { pending: None, out });
        id
    }

    /// Forgets view `id` and any request it left.
    pub fn leave(&self, id: u64) {
        self.lock().views.remove(&id);
    }

    /// Sets view `id`'s request, replacing one not yet started.
    pub fn submit(&self, id: u64, request: RenderRequest) {
        if let Some(slot) = self.lock().views.get_mut(&id) {
            slot.pending = Some(request);
            self.wake.notify_one();
        }
    }

    /// Stops the render thread once it finishes its frame.
    pub fn close(&self) {
        self.lock().closed = true;
        self.wake.notify_all();
    }

    /// The next view's request, in turn after the last served; blocks until there is one.
    /// `None` once the hub is closed.
    fn next(&self) -> Option<(u64, RenderRequest, UnboundedSender<Outgoing>)> {
        let mut s = self.lock();
        loop {
            if s.closed {
                return None;
            }
            let last = s.last_served;
            let id = s
                .views
                .range(last + 1..)
                .chain(s.views.range(..=last))
                .find(|(_, slot)| slot.pending.is_some())
                .map(|(&id, _)| id);
            if let Some(id) = id {
                s.last_served = id;
                let slot = s.views.get_mut(&id).expect("found above");
                let request = slot.pending.take().expect("found above");
                return Some((id, request, slot.out.clone()));
            }
            s = self.wake.wait(s).unwrap_or_else(|e| e.into_inner());
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HubState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The wall time an interactive frame may take, rendering and encoding: 60 ms leaves the
/// transfer, the decoding and the drawing on the page a third of 10 frames per second. The
/// reduced size follows from the last frames' times.
const INTERACTIVE_BUDGET_MS: f64 = 60.0;

/// The smallest and largest fraction of the full size of an interactive frame (at most half,
/// as ParaView's default image reduction factor of 2: interaction never costs a still).
const MIN_SCALE: f64 = 0.15;
const MAX_SCALE: f64 = 0.5;

/// JPEG quality of interactive frames.
const JPEG_QUALITY: u8 = 80;

/// Levels of detail of interactive frames, when the volume has coarser levels (a multiscale
/// store on sort-first units): each brick at the coarsest level whose voxels project to at most
/// this many pixels of the reduced frame. Stills keep the server's own setting (`--lod-error`,
/// 0 by default: the finest level, the bytes `sortfirst render` writes).
const INTERACTIVE_LOD_ERROR: f32 = 1.5;

/// What every rank of a session renders next: a request at the size rank 0 chose for it.
#[derive(Serialize, Deserialize)]
struct Order {
    request: RenderRequest,
    width: usize,
    height: usize,
}

/// The renderer and what it was last asked for.
pub struct Engine {
    renderer: Renderer,
    /// The request's transfer function the renderer is classified for (its JSON).
    tf_key: Option<String>,
    /// Each view's fraction of the full size for interactive frames.
    scales: HashMap<u64, f64>,
    /// The level-of-detail error of ray-cast stills, and of interactive frames.
    lod_error: (f32, f32),
    /// How frames are split without and with shadows: the server's own distribution for the
    /// one it was started with, sort-first units or the shadows' defaults for the other.
    ray_casting: Distribution,
    shadowed: Distribution,
}

impl Engine {
    pub fn new(renderer: Renderer) -> Self {
        let base = renderer.options().distribution.clone();
        let (ray_casting, shadowed) = match &base {
            Distribution::Shadows(_) => (Distribution::SortFirst(SortFirst::default()), base),
            d => (d.clone(), Distribution::Shadows(Shadows::default())),
        };
        let still = renderer.options().params.lod_error;
        let levels =
            renderer.prepared().source.levels().levels() > 1 && matches!(ray_casting, Distribution::SortFirst(_));
        let interactive = if levels { still.max(INTERACTIVE_LOD_ERROR) } else { still };
        Self { renderer, tf_key: None, scales: HashMap::new(), lod_error: (still, interactive), ray_casting, shadowed }
    }

    /// Serves the hub's requests until it closes, on units started for each frame.
    pub fn run(self, hub: &Hub) {
        self.serve(hub, Host::Start)
    }

    /// Serves the hub's requests until it closes, on `host`: with [`Host::On`], this is rank 0
    /// of a session whose other ranks [`Engine::follow`] it: each frame's order reaches them
    /// through the communicator first, and when the hub closes, the end of the session.
    pub fn serve(mut self, hub: &Hub, host: Host) {
        while let Some((id, request, out)) = hub.next() {
            let message = match self.frame(id, &request, host) {
                Ok(bytes) => Outgoing::Frame(bytes),
                Err(e) => Outgoing::Error(e),
            };
            // A view that closed meanwhile drops the frame: nothing else was spent on it.
            let _ = out.send(message);
        }
        if let Host::On(comm) = host {
            let _ = comm.broadcast(Some(&[]), 0);
        }
    }

    /// A rank other than 0 of a session: renders its units' share of every frame rank 0
    /// orders, with the same settings, until rank 0 ends the session. A frame that fails here
    /// fails alike at rank 0, which answers the page; a failure of the communicator ends it.
    pub fn follow(mut self, comm: &dyn Communicator) -> Result<(), CommError> {
        loop {
            let bytes = comm.broadcast(None, 0)?;
            if bytes.is_empty() {
                return Ok(());
            }
            let order: Order = serde_json::from_slice(&bytes).expect("rank 0 sends orders it serialised");
            // Rank 0 fails alike and says why; a broken communicator fails the next order.
            let _ = self.render(&order.request, order.width, order.height, Host::On(comm));
        }
    }

    /// Takes the settings of request `r` (transfer function, shadows, render parameters) and
    /// renders its camera at `w` × `h` on `host`: the frame at the display unit.
    fn render(&mut self, r: &RenderRequest, w: usize, h: usize, host: Host) -> Result<Option<Frame>, String> {
        self.set_transfer_function(r)?;
        let distribution = if r.shadows { &self.shadowed } else { &self.ray_casting };
        if self.renderer.options().distribution != *distribution {
            self.renderer.set_distribution(distribution.clone());
        }
        let lod_error = match (r.shadows, r.interacting) {
            (true, _) => 0.0,
            (false, true) => self.lod_error.1,
            (false, false) => self.lod_error.0,
        };
        let params = RenderParams {
            // Shadowed frames are lit by their light; the headlight is ray casting's.
            shading: (r.shade && !r.shadows).then(Shading::default),
            background: r.background,
            clip: Clip { crop: r.crop, plane: r.clip_plane },
            lod_error,
            // Interactive frames never wait on a load where the units hold a pinned level.
            show_resident: r.interacting,
            ..self.renderer.options().params
        };
        self.renderer.set_params(params);
        let mut rendered: Option<Frame> = None;
        self.renderer
            .render_frames_on(host, std::slice::from_ref(&r.camera), w, h, |f| {
                rendered = Some(f);
                Ok(())
            })
            .map_err(|e| chain(&e))?;
        Ok(rendered)
    }

    /// Renders and encodes one request of view `id`.
    fn frame(&mut self, id: u64, r: &RenderRequest, host: Host) -> Result<Vec<u8>, String> {
        let (full_w, full_h) = (r.width as usize, r.height as usize);
        let scale = if r.interacting { *self.scales.entry(id).or_insert(MAX_SCALE) } else { 1.0 };
        let (w, h) = (scaled(full_w, scale), scaled(full_h, scale));
        if let Host::On(comm) = host {
            let order =
                serde_json::to_vec(&Order { request: r.clone(), width: w, height: h }).expect("orders serialise");
            comm.broadcast(Some(&order), 0).map_err(|e| format!("sending the frame to the ranks: {e}"))?;
        }
        let t = Instant::now();
        let frame = self.render(r, w, h, host)?.ok_or("the units returned no frame")?;
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let rgb = rgb_of(&frame.rgba);
        let (image, format) = if r.interacting {
            let mut jpeg = Vec::new();
            jpeg_encoder::Encoder::new(&mut jpeg, JPEG_QUALITY)
                .encode(&rgb, w as u16, h as u16, jpeg_encoder::ColorType::Rgb)
                .map_err(|e| format!("encoding JPEG: {e}"))?;
            (jpeg, "jpeg")
        } else {
            (encode_png_rgb(w, h, &rgb).map_err(|e| format!("encoding PNG: {e}"))?, "png")
        };
        let encode_ms = t.elapsed().as_secs_f64() * 1e3;
        if r.interacting {
            let total = (render_ms + encode_ms).max(1.0);
            let next = (scale * (INTERACTIVE_BUDGET_MS / total).sqrt()).clamp(MIN_SCALE, MAX_SCALE);
            // Halfway to the estimate, so one slow frame does not halve the next.
            self.scales.insert(id, 0.5 * (scale + next));
        }
        let header = FrameHeader {
            seq: r.seq,
            width: w,
            height: h,
            quality: if r.interacting { Quality::Interactive } else { Quality::Still },
            format: format.into(),
            render_ms,
            encode_ms,
            stages: frame
                .report
                .stages()
                .iter()
                .map(|st| (st.name.clone(), st.units.iter().map(|u| u.compute_ms).fold(0.0, f64::max)))
                .collect(),
            units: unit_reports(&frame.report, w, h),
        };
        Ok(encode_frame(&header, &image))
    }

    /// Classifies the bricks for the request's transfer function, unless they already are.
    fn set_transfer_function(&mut self, r: &RenderRequest) -> Result<(), String> {
        let key = serde_json::to_string(&r.tf).expect("a request serialises");
        if self.tf_key.as_deref() == Some(key.as_str()) {
            return Ok(());
        }
        let mut tf = match (&r.tf.preset, &r.tf.paraview) {
            (Some(name), _) => {
                TransferFunction::builtin(name).ok_or_else(|| format!("tf preset {name:?}: not a built-in preset"))?
            }
            (None, Some(json)) => {
                TransferFunction::from_json_str(&json.to_string(), None, std::path::Path::new("the page's preset"))
                    .map_err(|e| chain(&e))?
            }
            (None, None) => return Err("tf: no preset given".into()),
        };
        if let Some([lo, hi]) = r.tf.window {
            tf = tf.rescaled(tf.x_range(), (lo, hi));
        }
        self.renderer.set_transfer_function(tf).map_err(|e| chain(&e))?;
        self.tf_key = Some(key);
        Ok(())
    }
}

fn scaled(full: usize, scale: f64) -> usize {
    ((full as f64 * scale).round() as usize).clamp(1, full)
}

/// Each unit's rectangle and work, from the frame's report.
fn unit_reports(report: &Report, w: usize, h: usize) -> Vec<UnitReport> {
    match report {
        Report::SortFirst(f) => f
            .units
            .iter()
            .map(|u| UnitReport {
                rank: u.rank,
                region: u.region,
                render_ms: u.render_ms,
                load_ms: u.load_ms,
                bricks: u.bricks_needed,
                loaded: u.bricks_loaded,
                cache_hits: u.cache.as_ref().map_or(0, |c| c.hits),
                cache_misses: u.cache.as_ref().map_or(0, |c| c.misses),
            })
            .collect(),
        // A shadowed unit's share is a region of the light buffer, not of the screen: no
        // rectangle to draw, its times and bricks charted all the same.
        Report::Shadows(s) => s
            .units
            .iter()
            .map(|u| UnitReport {
                rank: u.rank,
                region: [0, 0, 0, 0],
                render_ms: u.render_ms,
                load_ms: u.cache.as_ref().map_or(0.0, |c| c.wait_ms),
                bricks: u.bricks_read,
                loaded: u.cache.as_ref().map_or(0, |c| c.misses + c.precached),
                cache_hits: u.cache.as_ref().map_or(0, |c| c.hits),
                cache_misses: u.cache.as_ref().map_or(0, |c| c.misses),
            })
            .collect(),
        Report::Single(s) => vec![UnitReport {
            rank: 0,
            region: [0, 0, w, h],
            render_ms: s.render_ms,
            load_ms: 0.0,
            bricks: 0,
            loaded: 0,
            cache_hits: 0,
            cache_misses: 0,
        }],
        _ => Vec::new(),
    }
}
