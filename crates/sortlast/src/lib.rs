//! The sort-last baseline (paper §6.4).
