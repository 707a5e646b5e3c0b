//! One module per subcommand.

pub mod animate;
pub mod convert;
pub mod demo;
pub mod generate;
pub mod info;
pub mod path;
pub mod render;
pub mod view;
