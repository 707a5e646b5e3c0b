//! Tests of half-angle slicing against independent answers: the plain ray caster (shadows
//! off), exact shadowed images for lights along the eye rays, and an analytic shadow; then the
//! N-unit hybrid renderer against the one-unit renderer.

mod common;
mod single;
mod store;
mod units;
