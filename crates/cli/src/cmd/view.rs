//! `sortfirst view [VOLUME] [--units N] [--port P] [--bind ADDR]`: the browser viewer. Serves a
//! page (and its WebSocket) that shows the volume rendered here, on sort-first units, and
//! prints the URL to open; without a volume, a generated Shepp–Logan phantom.

use crate::cluster_run::ClusterArgs;
use crate::mode::{mode, Fallback};
use crate::pipeline::LookArgs;
use crate::shadow_run::ShadowArgs;
use anyhow::{bail, Context, Result};
use clap::{ArgMatches, Args};
use sortfirst::cluster::ClusterError;
use sortfirst::prepare::is_store;
use sortfirst::volume::generate::{generate, GeneratorKind};
use sortfirst::volume::{formats, ScalarType};
use sortfirst::{Backend, Host, Options, Renderer};
use sortfirst_viewer::{Engine, Hello, TfChoice};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Mutex;

#[derive(Args)]
pub struct ViewArgs {
    /// A volume file or a brick store (default: a generated Shepp–Logan phantom, 192×192×160).
    pub volume: Option<PathBuf>,
    #[command(flatten)]
    pub look: LookArgs,
    /// The port to listen on (0: any free port).
    #[arg(long, default_value_t = 8421)]
    pub port: u16,
    /// The address to listen on: 127.0.0.1 (this machine only) unless given, e.g. 0.0.0.0 to
    /// let other machines connect (they still need the URL's token).
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    pub bind: IpAddr,
    #[command(flatten)]
    pub cluster: ClusterArgs,
    #[command(flatten)]
    pub shadow: ShadowArgs,
    /// A level of a multiscale store every sort-first unit holds whole (e.g. the coarsest):
    /// interactive frames draw from it where a brick has not arrived yet, and never wait on a
    /// load; the still after them waits for every brick.
    #[arg(long, value_name = "LEVEL")]
    pub pin_level: Option<usize>,
}

pub fn run(args: ViewArgs, matches: &ArgMatches) -> Result<()> {
    let size = (1024, 1024);
    let store = args.volume.as_deref().is_some_and(is_store);
    let mode = mode(matches, &args.look, &args.cluster, &args.shadow, (store, Fallback::SortFirst), size)?;
    let tf = args.look.transfer_function()?;
    let mut distribution = mode.distribution;
    match (&mut distribution, args.pin_level) {
        (sortfirst::Distribution::SortFirst(s), level) => s.cache.pin_level = level,
        (_, Some(_)) => bail!("--pin-level: a pinned level is for sort-first units"),
        (_, None) => {}
    }
    let options = Options {
        prepare: args.look.prepare_options(),
        distribution,
        units: mode.units,
        params: args.look.render_params(),
    };
    let (renderer, name, histogram) = match &args.volume {
        Some(path) if store => {
            let name = path.display().to_string();
            let histogram = sortfirst_viewer::store_histogram(path, sortfirst_viewer::HISTOGRAM_SAMPLES)
                .with_context(|| format!("reading {}", path.display()))?;
            (Renderer::open(path, tf, options)?, name, histogram)
        }
        Some(path) => {
            let volume =
                formats::read_volume_at(path, args.look.time).with_context(|| format!("reading {}", path.display()))?;
            let histogram = sortfirst_viewer::histogram(&volume);
            (Renderer::from_volume(&volume, tf, options)?, path.display().to_string(), histogram)
        }
        None => {
            let volume = generate(GeneratorKind::SheppLogan, [192, 192, 160], ScalarType::U8)?;
            let histogram = sortfirst_viewer::histogram(&volume);
            (Renderer::from_volume(&volume, tf, options)?, "Shepp–Logan phantom (generated)".into(), histogram)
        }
    };
    let hello = sortfirst_viewer::hello(&renderer, &name, histogram, initial_tf(&args.look)?);
    let addr = SocketAddr::new(args.bind, args.port);
    if mode.units.backend == Backend::Mpi {
        return serve_on_ranks(renderer, hello, addr, &name, mode.units.count);
    }
    let runtime = server_runtime()?;
    runtime.block_on(async move {
        let running = sortfirst_viewer::start(renderer, hello, addr).await?;
        println!("sortfirst viewer of {name}: open {}", running.url());
        println!("(Ctrl-C stops it)");
        running.wait().await?;
        Ok(())
    })
}

/// The tokio runtime of the server: the page and its sockets (rendering has threads of its own).
fn server_runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the server's runtime")
}

/// Under `mpirun` (`--cluster mpi`): every rank renders its unit's share of each frame; rank 0
/// also serves the page and orders each frame to the other ranks through the communicator
/// (the requests it takes from the views, at the sizes it chooses). Runs until stopped.
fn serve_on_ranks(renderer: Renderer, hello: Hello, addr: SocketAddr, name: &str, n: usize) -> Result<()> {
    let renderer = Mutex::new(Some(renderer));
    let hello = Mutex::new(Some(hello));
    let session = sortfirst::cluster::run_units(Backend::Mpi, n, |comm| {
        let taken = renderer.lock().unwrap_or_else(|e| e.into_inner()).take();
        let engine = Engine::new(taken.expect("one session per process"));
        if comm.rank() != 0 {
            return Ok(engine.follow(comm)?);
        }
        let hello = hello.lock().unwrap_or_else(|e| e.into_inner()).take().expect("one session per process");
        let config = |e: &dyn std::fmt::Display| ClusterError::Config(format!("{e:#}"));
        let runtime = server_runtime().map_err(|e| config(&e))?;
        let running = runtime.block_on(sortfirst_viewer::listen(hello, addr)).map_err(|e| config(&e))?;
        println!("sortfirst viewer of {name} on {n} MPI ranks: open {}", running.url());
        println!("(Ctrl-C stops it)");
        engine.serve(&running.hub(), Host::On(comm));
        Ok(())
    });
    session.context("serving on the MPI ranks")
}

/// The page's first transfer function: the built-in preset `--tf` names, or the preset of the
/// `--tf` file (`--preset` picks one by name, else the first), as ParaView JSON.
fn initial_tf(look: &LookArgs) -> Result<TfChoice> {
    let path = std::path::Path::new(&look.tf);
    if !path.is_file() {
        return Ok(TfChoice { preset: Some(look.tf.clone()), paraview: None, window: None });
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let presets = match json {
        serde_json::Value::Array(list) => list,
        one => vec![one],
    };
    let wanted = |p: &serde_json::Value| {
        look.preset.as_deref().is_none_or(|n| p.get("Name").and_then(|v| v.as_str()) == Some(n))
    };
    let preset = presets.into_iter().find(wanted).context("--preset: no preset of that name in the --tf file")?;
    Ok(TfChoice { preset: None, paraview: Some(preset), window: None })
}
