//! The instruction sets of the project's kernels chosen at run time, and the one choice per
//! process: the ray caster's sample batches (`sortfirst_render`) and bricking's min/max
//! reductions ([`crate::bricks`]) each come in a plain build and an AVX2 build of the same
//! operations, and both follow [`Simd::selected`], so `SORTFIRST_SIMD=scalar` runs the plain
//! code everywhere (to check the two agree, or on a CPU whose AVX2 is suspect).
//!
//! The build targets the baseline CPU, so one binary runs everywhere; a function compiled for
//! AVX2 (`#[target_feature]`) is called only where [`Simd::Avx2`] is available.

/// The kernels a computation has, as a choice for a frame or a process: the ray caster's
/// batches and bricking's reductions each have one of each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Simd {
    /// Lane by lane, on any CPU.
    Scalar,
    /// A vector register of 256 bits per instruction: eight f32 samples, 32 u8 samples (x86-64
    /// with AVX2, FMA, BMI1/2, LZCNT and POPCNT).
    Avx2,
}

impl Simd {
    /// Its name, as `SORTFIRST_SIMD` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Simd::Scalar => "scalar",
            Simd::Avx2 => "avx2",
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn is_available(self) -> bool {
        match self {
            Simd::Scalar => true,
            Simd::Avx2 => avx2_detected(),
        }
    }

    /// The fastest kernel this CPU can run.
    pub fn best() -> Simd {
        if Simd::Avx2.is_available() {
            Simd::Avx2
        } else {
            Simd::Scalar
        }
    }

    /// The kernel of this process, decided on first use and kept: what `SORTFIRST_SIMD`
    /// asks for on this CPU ([`SimdMode::from_env_value`], [`SimdMode::kernel`]).
    ///
    /// # Panics
    /// If `SORTFIRST_SIMD` holds something else than `auto`, `scalar` or `avx2`, or asks for a
    /// kernel the CPU cannot run: a program checks the variable at startup (the `sortfirst`
    /// binary does) to report that as an error instead.
    pub fn selected() -> Simd {
        static SELECTED: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
        *SELECTED.get_or_init(|| {
            let value = std::env::var(SimdMode::ENV).ok();
            let mode = SimdMode::from_env_value(value.as_deref()).unwrap_or_else(|| {
                panic!("{}={:?} is none of auto, scalar, avx2", SimdMode::ENV, value.unwrap_or_default())
            });
            mode.kernel().unwrap_or_else(|| panic!("{}={}, but this CPU cannot run it", SimdMode::ENV, mode.name()))
        })
    }
}

/// What the environment variable `SORTFIRST_SIMD` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimdMode {
    /// Unset or `auto`: the best kernel the CPU has.
    Auto,
    /// `scalar` or `avx2`: that kernel.
    Only(Simd),
}

impl SimdMode {
    /// The variable's name.
    pub const ENV: &'static str = "SORTFIRST_SIMD";

    /// The mode of the variable's value (`None` where it is unset); `None` for a value other
    /// than `auto`, `scalar` and `avx2`.
    pub fn from_env_value(value: Option<&str>) -> Option<SimdMode> {
        match value {
            None | Some("auto") => Some(SimdMode::Auto),
            Some("scalar") => Some(SimdMode::Only(Simd::Scalar)),
            Some("avx2") => Some(SimdMode::Only(Simd::Avx2)),
            Some(_) => None,
        }
    }

    /// The kernel it selects on this CPU; `None` where it names one the CPU cannot run.
    pub fn kernel(self) -> Option<Simd> {
        match self {
            SimdMode::Auto => Some(Simd::best()),
            SimdMode::Only(simd) => simd.is_available().then_some(simd),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SimdMode::Auto => "auto",
            SimdMode::Only(simd) => simd.name(),
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn avx2_detected() -> bool {
    // `std` caches the CPUID answers.
    is_x86_feature_detected!("avx2")
        && is_x86_feature_detected!("fma")
        && is_x86_feature_detected!("bmi1")
        && is_x86_feature_detected!("bmi2")
        && is_x86_feature_detected!("lzcnt")
        && is_x86_feature_detected!("popcnt")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_detected() -> bool {
    false
}
