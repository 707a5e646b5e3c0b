//! [`Balancer`]: which load balancing a run uses (`--balance cost|ray-length|performance|static`).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// How the screen is split among the units each frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Balancer {
    /// Cost-based (§4.3) on a cost that predicts each pixel's render time: the work a ray of
    /// the current frame does (samples up to early termination, brick and macrocell segments,
    /// ray setup), estimated by a coarse march of one ray per cost cell; split at equal cost
    /// ([`crate::cost_partition_full`], staged: [`crate::staged`]).
    #[default]
    Cost,
    /// Cost-based on the paper's cost (§4.3): the length of each pixel's ray inside non-empty
    /// bricks.
    RayLength,
    /// Performance-based (§6.2's comparison): the previous frame's render times
    /// ([`crate::performance_partition`]).
    Performance,
    /// The uniform split, never changed ([`crate::Partition::uniform`]).
    Static,
}

impl Balancer {
    pub const ALL: [Balancer; 4] = [Balancer::Cost, Balancer::RayLength, Balancer::Performance, Balancer::Static];

    pub fn name(self) -> &'static str {
        match self {
            Balancer::Cost => "cost",
            Balancer::RayLength => "ray-length",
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
#[error("unknown balancer {given:?}: expected cost, ray-length, performance or static")]
pub struct UnknownBalancer {
    pub given: String,
}

impl FromStr for Balancer {
    type Err = UnknownBalancer;

    /// `cost`, `ray-length`, `performance` or `static` (ASCII case ignored).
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
        assert_eq!("ray-length".parse::<Balancer>(), Ok(Balancer::RayLength));
        assert_eq!("equal".parse::<Balancer>(), Err(UnknownBalancer { given: "equal".into() }));
        assert_eq!(Balancer::default(), Balancer::Cost);
    }
}
