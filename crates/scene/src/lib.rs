//! What is looked at and how: transfer functions in ParaView's preset JSON, cameras in VTK's
//! terms, and camera paths for animations. Conventions are in `docs/conventions.md`.
//!
//! Architecture invariant: everything here is plain data plus pure functions; parsing returns a
//! [`SceneError`] naming the file and field, never panics.

pub mod camera;
pub mod camera_path;
pub mod error;
pub mod tf;

pub use camera::{Camera, CameraFrame, PixelOrder, Plane, Ray};
pub use camera_path::{CameraPath, Keyframe};
pub use error::SceneError;
pub use tf::{ColorSpace, TransferFunction};
