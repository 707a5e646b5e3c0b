//! Built-in presets, embedded as ParaView preset JSON (`crates/scene/presets/builtin.json`, which
//! users may copy, edit and load with [`TransferFunction::from_json_file`]).
//!
//! | name | data | what shows |
//! |---|---|---|
//! | `ct-bone` | CT in Hounsfield units | bone: transparent below 150 HU, rising to 0.35 at 300 HU (cancellous), 0.75 at 1000 HU (cortical), 0.85 at 3071 |
//! | `ct-skin` | CT in Hounsfield units | skin surface: transparent below -600 HU, 0.2 at -400 (the air/skin boundary), soft tissue 0.3 at 100, bone 0.45–0.6 |
//! | `mri-brain` | u8 T1 MRI, 0..255 (e.g. the MNI152 / avg152 T1 head) | background and CSF transparent (< 30), skin/skull faint (0.015–0.03 for 70–100), brain tissue visible (0.12 at 130 to 0.35 at 255) |
//! | `cloud` | u8 density | faint grey fog: 0 below 40, 0.08 at 255 |
//! | `grey-ramp` | u8 | black→white, opacity 0 at 40 to 0.8 at 255 (the benchmark's function) |
//!
//! The CT presets have nodes from -1024 to 3071 HU ([`HU_RANGE`]), so they apply directly to i16
//! CT stored in HU (including generated data stored as `round(v * 4095) - 1024`). For u16 CT
//! stored as HU + 1024 (generated data stored as `round(v * 4095)`, or DICOM without the
//! rescale intercept applied) shift them: `tf.rescaled(HU_RANGE, (0.0, 4095.0))`. The u8
//! presets map to other ranges the same way, e.g. `rescaled((0.0, 255.0), (0.0, 1.0))` for f32
//! data in `[0, 1]`.

use super::TransferFunction;
use crate::error::SceneError;
use std::path::Path;

/// The built-in presets as ParaView preset JSON text.
pub const BUILTIN_PRESETS_JSON: &str = include_str!("../../presets/builtin.json");

/// The Hounsfield-unit interval the CT presets span: air (-1024) to the top of 12-bit CT (3071).
pub const HU_RANGE: (f64, f64) = (-1024.0, 3071.0);

/// The names in `builtin.json`, in file order (a test keeps the two in step).
const NAMES: &[&str] = &["ct-bone", "ct-skin", "mri-brain", "cloud", "grey-ramp"];

/// The origin named in errors about the built-in presets.
const ORIGIN: &str = "<built-in presets>";

impl TransferFunction {
    /// The built-in preset `name`, or `None` if there is none (see [`Self::builtin_names`]).
    pub fn builtin(name: &str) -> Option<TransferFunction> {
        Self::builtin_preset(name).ok()
    }

    /// The built-in preset `name`; [`SceneError::NoSuchPreset`] lists the names there are.
    pub fn builtin_preset(name: &str) -> Result<TransferFunction, SceneError> {
        Self::from_json_str(BUILTIN_PRESETS_JSON, Some(name), Path::new(ORIGIN))
    }

    /// A transfer function named as users name one (the command line's `--tf`): a ParaView
    /// preset file (its preset `preset`, else the first), else a built-in preset.
    pub fn from_name_or_file(spec: &str, preset: Option<&str>) -> Result<TransferFunction, SceneError> {
        let path = Path::new(spec);
        if path.exists() {
            return Self::from_json_file(path, preset);
        }
        Self::builtin(spec)
            .ok_or_else(|| SceneError::UnknownTransferFunction { spec: spec.to_string(), available: NAMES.join(", ") })
    }

    /// The names of the built-in presets.
    pub fn builtin_names() -> &'static [&'static str] {
        NAMES
    }
}
