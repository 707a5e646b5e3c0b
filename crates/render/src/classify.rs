//! Post-classification: the transfer function as a lookup table over the volume's stored value
//! range, premultiplied and opacity-corrected for the sample distance, plus the queries that
//! empty-space skipping needs ("can any value in this range be visible?").

use sortfirst_scene::TransferFunction;
use sortfirst_volume::bricks::{BinMapping, BinMask};
use sortfirst_volume::{ValueScale, N_BINS};

/// Entries of the lookup table, spread evenly over the volume's stored value range. For u8
/// data that is 16 entries per stored step; for 12-bit CT one per step; for u16 one per 16.
pub const LUT_SIZE: usize = 4096;

/// The transfer function prepared for one volume and one sample distance.
///
/// Entry `e` holds the classification of stored value `min + e * step`: premultiplied colour
/// and opacity corrected to `1 - (1 - a)^(dt / unit_distance)`. A sample takes the nearest entry.
#[derive(Clone, Debug)]
pub struct Classifier {
    lut: Box<[[f32; 4]; LUT_SIZE]>,
    min: f32,
    inv_step: f32,
    /// `visible_prefix[e]` = number of entries before `e` with non-zero opacity.
    visible_prefix: Vec<u32>,
    bins: BinMask,
    sample_distance: f32,
}

impl Classifier {
    /// Builds the table for stored values `stored_range`, mapped to data units by `scale`.
    pub fn new(
        tf: &TransferFunction,
        stored_range: [f32; 2],
        scale: ValueScale,
        mapping: &BinMapping,
        sample_distance: f32,
        unit_distance: f32,
    ) -> Self {
        let [min, max] = stored_range;
        let step = (max - min) / (LUT_SIZE - 1) as f32;
        let inv_step = if step > 0.0 { 1.0 / step } else { 0.0 };
        let exponent = (sample_distance / unit_distance) as f64;
        let lut: Box<[[f32; 4]; LUT_SIZE]> = (0..LUT_SIZE)
            .map(|e| {
                let data = scale.to_data((min + e as f32 * step) as f64);
                let a = tf.opacity(data).clamp(0.0, 1.0);
                let alpha = if a >= 1.0 { 1.0 } else { 1.0 - (1.0 - a).powf(exponent) };
                let [r, g, b] = tf.color(data);
                [(r * alpha) as f32, (g * alpha) as f32, (b * alpha) as f32, alpha as f32]
            })
            .collect::<Vec<_>>()
            .into_boxed_slice()
            .try_into()
            .expect("LUT_SIZE entries");
        let mut visible_prefix = Vec::with_capacity(LUT_SIZE + 1);
        visible_prefix.push(0);
        for e in lut.iter() {
            let last = *visible_prefix.last().unwrap();
            visible_prefix.push(last + u32::from(e[3] > 0.0));
        }
        let mut cls = Self { lut, min, inv_step, visible_prefix, bins: BinMask::default(), sample_distance };
        for b in 0..N_BINS {
            let (lo, hi) = mapping.bin_interval(b);
            if cls.range_visible(lo, hi) {
                cls.bins.set(b);
            }
        }
        cls
    }

    /// The table entry of stored value `v`.
    #[inline(always)]
    pub fn index(&self, v: f32) -> usize {
        // `max`/`min` clamp to the table and map NaN to entry 0.
        let x = ((v - self.min) * self.inv_step + 0.5).max(0.0).min((LUT_SIZE - 1) as f32);
        // SAFETY: x is finite and in [0, LUT_SIZE - 1].
        unsafe { x.to_int_unchecked::<u32>() as usize }
    }

    /// Premultiplied, opacity-corrected RGBA of stored value `v`.
    #[inline(always)]
    pub fn lookup(&self, v: f32) -> [f32; 4] {
        self.lut[self.index(v)]
    }

    /// Whether any value in `[lo, hi]` (one table entry of slack either side, for rounding) has
    /// non-zero opacity. `false` proves every sample in the range transparent.
    pub fn range_visible(&self, lo: f32, hi: f32) -> bool {
        let a = self.index(lo).saturating_sub(1);
        let b = (self.index(hi) + 1).min(LUT_SIZE - 1);
        self.visible_prefix[b + 1] > self.visible_prefix[a]
    }

    /// The value bins with a visible entry: a brick whose bins miss them is culled.
    pub fn bins(&self) -> &BinMask {
        &self.bins
    }

    /// Whether the transfer function makes every value transparent.
    pub fn is_transparent(&self) -> bool {
        self.visible_prefix[LUT_SIZE] == 0
    }

    pub fn sample_distance(&self) -> f32 {
        self.sample_distance
    }
}
