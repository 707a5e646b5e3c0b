//! Volumetric shadows by half-angle slicing (paper §5.2).
