//! The bricks a unit holds for one pass: [`Resident`], shared with the other distributions from
//! `sortfirst-cache`.

pub use sortfirst_cache::source::Resident;
