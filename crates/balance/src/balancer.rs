//! [`Balancer`]: which load balancing a run uses (`--balance cost|performance|static`).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// How the screen is split among the units each frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Balancer {
    /// Cost-based (§4.3): the current frame's per-pixel cost estimate, split at equal cost
    /// ([`crate::cost_partition_full`], staged: [`crate::staged`]). The paper's method.
    #[default]
    Cost,
    /// Performance-based (§6.2's comparison): the previous frame's render times
    /// ([`crate::performance_partition`]).
    Performance,
    /// The uniform split, never changed ([`crate::Partition::uniform`]).
    Static,
}

impl Balancer {
    pub const ALL: [Balancer; 3] = [Balancer::Cost, Balancer::Performance, Balancer::Static];

    pub fn name(self) -> &'static str {
        match self {
            Balancer::Cost => "cost",
            Balancer::Performance => "performance",
            Balancer::Static => "static",
        }
    }
}

impl fmt::Display for Balancer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A `--balance` value that names no balancer.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("unknown balancer {given:?}: expected cost, performance or static")]
pub struct UnknownBalancer {
    pub given: String,
}

impl FromStr for Balancer {
    type Err = UnknownBalancer;

    /// `cost`, `performance` or `static` (ASCII case ignored).
    fn from_str(s: &str) -> Result<Self, UnknownBalancer> {
        Balancer::ALL
            .into_iter()
            .find(|b| b.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownBalancer { given: s.to_owned() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints() {
        for b in Balancer::ALL {
            assert_eq!(b.to_string().parse::<Balancer>(), Ok(b));
            assert_eq!(serde_json::to_string(&b).unwrap(), format!("\"{b}\""));
        }
        assert_eq!("Performance".parse::<Balancer>(), Ok(Balancer::Performance));
        assert_eq!("equal".parse::<Balancer>(), Err(UnknownBalancer { given: "equal".into() }));
        assert_eq!(Balancer::default(), Balancer::Cost);
    }
}
