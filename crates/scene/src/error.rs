//! Errors of the scene crate; each names the file and the field at fault. Also the JSON helpers
//! every file type here shares (reading with a size cap and errors mapped, pretty writing).

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: malformed JSON: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path}: field `{field}`: {message}")]
    BadField { path: PathBuf, field: String, message: String },
    #[error("{path}: longer than {limit} bytes, which no transfer function, camera or camera path needs: is it the right file?")]
    TooLong { path: PathBuf, limit: u64 },
    #[error("{path}: this file holds {found}, not {expected}{hint}")]
    WrongKind { path: PathBuf, expected: &'static str, found: &'static str, hint: String },
    #[error("{path}: no preset named `{name}` (the file has: {available})")]
    NoSuchPreset { path: PathBuf, name: String, available: String },
    #[error("`{spec}`: no such file, and not a built-in preset (built-ins: {available})")]
    UnknownTransferFunction { spec: String, available: String },
}

impl SceneError {
    pub fn field(path: impl Into<PathBuf>, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::BadField { path: path.into(), field: field.into(), message: message.into() }
    }

    fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }
}

/// The kinds of JSON file this crate reads, so that a file given for another kind is named as
/// what it is rather than reported as a syntax error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum JsonKind {
    TransferFunction,
    Camera,
    CameraPath,
    /// A bare list of keyframes (a camera path without its `keyframes` object).
    KeyframeList,
}

impl JsonKind {
    fn describe(self) -> &'static str {
        match self {
            JsonKind::TransferFunction => "a transfer function (ParaView preset JSON)",
            JsonKind::Camera => "a camera (position, focal_point, view_up)",
            JsonKind::CameraPath => "a camera path ({\"keyframes\": [...]})",
            JsonKind::KeyframeList => "a bare list of keyframes",
        }
    }

    fn flag(self) -> &'static str {
        match self {
            JsonKind::TransferFunction => "--tf",
            JsonKind::Camera => "--camera",
            JsonKind::CameraPath | JsonKind::KeyframeList => "--path",
        }
    }

    /// What a JSON value looks like, if it is one of the kinds here.
    fn of(v: &serde_json::Value) -> Option<JsonKind> {
        let has = |v: &serde_json::Value, keys: &[&str]| keys.iter().any(|k| v.get(k).is_some());
        match v {
            serde_json::Value::Object(_) if has(v, &["keyframes"]) => Some(JsonKind::CameraPath),
            serde_json::Value::Object(_) if has(v, &["position", "focal_point"]) => Some(JsonKind::Camera),
            serde_json::Value::Object(_) if has(v, &["RGBPoints", "Points"]) => Some(JsonKind::TransferFunction),
            serde_json::Value::Array(items) => match items.first() {
                Some(first) if has(first, &["time", "camera"]) => Some(JsonKind::KeyframeList),
                Some(first) if has(first, &["RGBPoints", "Points"]) => Some(JsonKind::TransferFunction),
                _ => None,
            },
            _ => None,
        }
    }
}

/// Parses JSON text of the kind `expected`: [`SceneError::WrongKind`] when the text is JSON of
/// another kind, else serde's errors as [`SceneError::Json`] for `origin` (its message keeps
/// the line and column, and names a missing field).
pub(crate) fn parse_json_as<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &Path,
    expected: JsonKind,
) -> Result<T, SceneError> {
    // Recognised first: a camera file parses as a preset whose fields are all missing.
    let found = serde_json::from_str::<serde_json::Value>(text).ok().as_ref().and_then(JsonKind::of);
    if let Some(found) = found.filter(|&f| f != expected) {
        let hint = if found == JsonKind::KeyframeList && expected == JsonKind::CameraPath {
            ": wrap the list as {\"keyframes\": [...]}".to_string()
        } else {
            format!(": give it with {}", found.flag())
        };
        return Err(SceneError::WrongKind {
            path: origin.into(),
            expected: expected.describe(),
            found: found.describe(),
            hint,
        });
    }
    serde_json::from_str(text).map_err(|source| SceneError::Json { path: origin.into(), source })
}

/// The longest JSON input read (a camera path of about 200,000 keyframes), so that a wrong path
/// such as `/dev/zero` is refused instead of read until memory runs out.
pub const MAX_JSON_BYTES: u64 = 64 << 20;

/// Reads a whole text file of at most [`MAX_JSON_BYTES`], mapping errors to [`SceneError::Io`].
pub(crate) fn read_text(path: &Path) -> Result<String, SceneError> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| SceneError::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(MAX_JSON_BYTES + 1).read_to_end(&mut bytes).map_err(|e| SceneError::io(path, e))?;
    if bytes.len() as u64 > MAX_JSON_BYTES {
        return Err(SceneError::TooLong { path: path.into(), limit: MAX_JSON_BYTES });
    }
    String::from_utf8(bytes).map_err(|e| {
        SceneError::io(path, std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not UTF-8 text: {e}")))
    })
}

/// Reads and parses a JSON file of the kind `expected` (see [`parse_json_as`]).
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path, expected: JsonKind) -> Result<T, SceneError> {
    parse_json_as(&read_text(path)?, path, expected)
}

/// `value` as pretty JSON text with a final newline (what the readers here read back).
pub(crate) fn to_json_text<T: serde::Serialize>(value: &T) -> String {
    let mut text = serde_json::to_string_pretty(value).expect("plain data serialises");
    text.push('\n');
    text
}
