//! The one validated mode of a `render` or `animate` command: which distribution runs on how
//! many units, chosen from the flags, and every flag given on the command line that the mode
//! cannot honour refused with what to do instead (no flag is ever silently ignored).

use crate::cluster_run::ClusterArgs;
use crate::pipeline::LookArgs;
use crate::shadow_run::ShadowArgs;
use anyhow::{bail, Result};
use clap::parser::ValueSource;
use clap::ArgMatches;
use sortfirst::{Distribution, Shadows, SortLast, Units};

/// What a command renders with.
pub struct Mode {
    pub distribution: Distribution,
    pub units: Units,
}

/// Flags (clap ids) that only sort-first units honour. (`--unit-memory` and `--loader-threads`
/// are every distribution's on units: their bricks come through a cache.)
const SORT_FIRST_ONLY: &[&str] = &["balance", "show_partition", "cache", "precache", "occlusion_culling", "chunks"];
/// Flags of units' brick caches: every distribution on units honours them.
const UNIT_MEMORY: &[&str] = &["unit_memory", "loader_threads"];
/// Flags that only sort-last units honour.
const SORT_LAST_ONLY: &[&str] = &["composite", "rle"];
/// Flags that only the shadowed renderer honours.
const SHADOWS_ONLY: &[&str] =
    &["light", "light_color", "light_intensity", "ambient", "slice_spacing", "light_buffer", "piece_weight"];
/// Flags that only units honour (any distribution on units).
const UNITS_ONLY: &[&str] = &["cluster", "network", "cost_factor"];

/// How a command renders when no flag asks for units.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Fallback {
    /// In one process (`render`).
    OneProcess,
    /// On one sort-first unit (`animate`, whose statistics are the units').
    SortFirst,
}

/// The mode of the flags of `render` or `animate` (`matches`: the command's own), for a volume
/// that is a brick store or not, on a `size` image.
pub fn mode(
    matches: &ArgMatches,
    look: &LookArgs,
    cluster: &ClusterArgs,
    shadow: &ShadowArgs,
    (is_store, fallback): (bool, Fallback),
    size: (usize, usize),
) -> Result<Mode> {
    let n = cluster.unit_count(1, size)?;
    let units = cluster.units(n);
    let flags = Given(matches);
    let refuse = |ids: &[&str], why: &str| flags.refuse(ids, why);
    let given = |id: &str| flags.on_command_line(id);
    if shadow.shadows {
        if cluster.sort_last() {
            bail!(
                "--shadows and --distribution sort-last: the shadowed renderer has its own partition; give one of them"
            );
        }
        refuse(&["shade"], "is for ray casting; --shadows renders by half-angle slicing, lit by its light")?;
        if given("ert") && look.ert < 1.0 {
            bail!("--ert {}: --shadows renders by half-angle slicing, which has no early ray termination; give --ert 1 or leave it out", look.ert);
        }
        refuse(
            SORT_FIRST_ONLY,
            "is for sort-first units; --shadows balances its own light-space partition and sweeps its bricks in slice \
             order (--unit-memory and --loader-threads apply)",
        )?;
        refuse(SORT_LAST_ONLY, "is for sort-last units (--distribution sort-last), not --shadows")?;
        refuse(&["network"], "prices sort-first and sort-last traffic; --shadows reports measured times")?;
        if n == 1 {
            refuse(&["piece_weight"], "balances the light partition of several units; give --units N")?;
        }
        let shadows = Shadows { memory: cluster.unit_memory(), ..shadow.shadows(cluster.cost_factor) };
        return Ok(Mode { distribution: Distribution::Shadows(shadows), units });
    }
    refuse(SHADOWS_ONLY, "is for shadowed frames; add --shadows")?;
    if cluster.sort_last() {
        refuse(
            SORT_FIRST_ONLY,
            "is for sort-first units, not --distribution sort-last (its units cache their static region by LRU; \
             --unit-memory and --loader-threads apply)",
        )?;
        refuse(&["cost_factor"], "is for sort-first units (the cost grid), not --distribution sort-last")?;
        let sort_last = SortLast { options: cluster.sort_last_options(), memory: cluster.unit_memory() };
        return Ok(Mode { distribution: Distribution::SortLast(sort_last), units });
    }
    refuse(SORT_LAST_ONLY, "is for sort-last units; add --distribution sort-last")?;
    if is_store || cluster.needs_units() || fallback == Fallback::SortFirst {
        return Ok(Mode { distribution: Distribution::SortFirst(cluster.sort_first()?), units });
    }
    let why = "is for render units; add --units N (or --unit-memory, --occlusion-culling on)";
    refuse(SORT_FIRST_ONLY, why)?;
    refuse(UNIT_MEMORY, why)?;
    refuse(UNITS_ONLY, why)?;
    Ok(Mode { distribution: Distribution::Single, units })
}

/// Checks the cluster flags of a command that renders on sort-first units only (`demo`).
pub fn sort_first_only(matches: &ArgMatches, cluster: &ClusterArgs, command: &str) -> Result<()> {
    if cluster.sort_last() {
        bail!("--distribution sort-last: {command} renders on sort-first units");
    }
    Given(matches).refuse(SORT_LAST_ONLY, &format!("is for sort-last units; {command} renders on sort-first units"))
}

/// The flags of a command's matches given on its command line (not defaults).
struct Given<'a>(&'a ArgMatches);

impl Given<'_> {
    fn on_command_line(&self, id: &str) -> bool {
        self.0.try_get_raw(id).is_ok() && self.0.value_source(id) == Some(ValueSource::CommandLine)
    }

    /// An error naming the first of `ids` given on the command line, with `why`.
    fn refuse(&self, ids: &[&str], why: &str) -> Result<()> {
        match ids.iter().find(|id| self.on_command_line(id)) {
            Some(id) => bail!("--{} {why}", id.replace('_', "-")),
            None => Ok(()),
        }
    }
}
