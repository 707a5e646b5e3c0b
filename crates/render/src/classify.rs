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
    /// The entries with non-zero opacity when they are one interval `[first, last]` (as most
    /// transfer functions make them): a sample's visibility is then two comparisons (in the
    /// x86-64 SIMD kernel).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    visible_interval: Option<(u32, u32)>,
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
        let first = lut.iter().position(|e| e[3] > 0.0);
        let last = lut.iter().rposition(|e| e[3] > 0.0);
        let visible_interval = match (first, last) {
            (Some(a), Some(b)) if visible_prefix[b + 1] - visible_prefix[a] == (b + 1 - a) as u32 => {
                Some((a as u32, b as u32))
            }
            _ => None,
        };
        let mut cls =
            Self { lut, min, inv_step, visible_prefix, visible_interval, bins: BinMask::default(), sample_distance };
        cls.bins = cls.bins_for(mapping);
        cls
    }

    /// The value bins of `mapping` holding a visible entry: what [`Classifier::bins`] is for
    /// the mapping the classifier was built with, here for another (a coarser level's).
    pub fn bins_for(&self, mapping: &BinMapping) -> BinMask {
        let mut bins = BinMask::default();
        for b in 0..N_BINS {
            let (lo, hi) = mapping.bin_interval(b);
            if self.range_visible(lo, hi) {
                bins.set(b);
            }
        }
        bins
    }

    /// The premultiplied colour of entry `e` for a sample standing for `weight` lattice steps
    /// where the table's stand for one: opacity `1 - (1 - a)^weight`, colour scaled with it.
    #[inline]
    pub(crate) fn entry_weighted(&self, e: usize, weight: u32) -> [f32; 4] {
        let s = self.entry(e);
        let a = s[3];
        if weight == 1 || a <= 0.0 || a >= 1.0 {
            return s;
        }
        let corrected = (1.0 - (1.0 - a as f64).powi(weight as i32)) as f32;
        let scale = corrected / a;
        [s[0] * scale, s[1] * scale, s[2] * scale, corrected]
    }

    /// The same classification for samples `stride` times as far apart: each entry's opacity
    /// corrected to `1 - (1 - a)^stride`, its colour scaled with it; the same entries (and so
    /// the same bins and ranges) are visible. What the cost estimate marches with.
    pub fn coarser(&self, stride: u32) -> Self {
        let mut coarse = self.clone();
        for (e, entry) in coarse.lut.iter_mut().enumerate() {
            *entry = self.entry_weighted(e, stride);
        }
        coarse.sample_distance *= stride as f32;
        coarse
    }

    /// The table entry of stored value `v`.
    #[inline(always)]
    pub fn index(&self, v: f32) -> usize {
        // `max`/`min` clamp to the table and map NaN to entry 0.
        let x = ((v - self.min) * self.inv_step + 0.5).max(0.0).min((LUT_SIZE - 1) as f32);
        // SAFETY: x is finite and in [0, LUT_SIZE - 1].
        unsafe { x.to_int_unchecked::<u32>() as usize }
    }

    /// [`Classifier::index`] of eight values at once, the same operations in the same order.
    ///
    /// # Safety
    /// The CPU has AVX2 (the ray caster's AVX2 kernel calls it, where it inlines).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn index_lanes(&self, v: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256i {
        use std::arch::x86_64::*;
        let x = _mm256_add_ps(
            _mm256_mul_ps(_mm256_sub_ps(v, _mm256_set1_ps(self.min)), _mm256_set1_ps(self.inv_step)),
            _mm256_set1_ps(0.5),
        );
        // `max`/`min` return their second operand for NaN, as `f32::max`/`f32::min` here.
        let x = _mm256_min_ps(_mm256_max_ps(x, _mm256_setzero_ps()), _mm256_set1_ps((LUT_SIZE - 1) as f32));
        _mm256_cvttps_epi32(x)
    }

    /// Premultiplied, opacity-corrected RGBA of stored value `v`.
    #[inline(always)]
    pub fn lookup(&self, v: f32) -> [f32; 4] {
        self.lut[self.index(v)]
    }

    /// Table entry `e` (an [`Classifier::index`], so below [`LUT_SIZE`]: the wrap only spares
    /// a bounds check).
    #[inline(always)]
    pub(crate) fn entry(&self, e: usize) -> [f32; 4] {
        self.lut[e % LUT_SIZE]
    }

    /// Bit `l` set where table entry `e[l]` (from [`Classifier::index_lanes`]) has non-zero
    /// opacity.
    ///
    /// # Safety
    /// The CPU has AVX2 (as for [`Classifier::index_lanes`]); every lane of `e` is a table index,
    /// so that the opacity read without an interval, float `4 * e + 3` of the table, is inside it.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn visible_lanes(&self, e: std::arch::x86_64::__m256i) -> u32 {
        use std::arch::x86_64::*;
        let visible = match self.visible_interval {
            Some((first, last)) => _mm256_andnot_si256(
                _mm256_cmpgt_epi32(_mm256_set1_epi32(first as i32), e),
                _mm256_cmpgt_epi32(_mm256_set1_epi32(last as i32 + 1), e),
            ),
            None => {
                let alpha = _mm256_i32gather_ps::<4>(self.lut.as_ptr().cast::<f32>().add(3), _mm256_slli_epi32::<2>(e));
                _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(alpha, _mm256_setzero_ps()))
            }
        };
        _mm256_movemask_ps(_mm256_castsi256_ps(visible)) as u32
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

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_volume::bricks::BinMapping;

    /// A coarser classifier is the one built for the longer sample distance (up to rounding),
    /// with the same entries visible.
    #[test]
    fn coarser_is_the_classifier_of_the_longer_distance() {
        let tf = TransferFunction::from_json_str(
            r#"{"RGBPoints":[0,0,0,1, 255,1,1,1],"Points":[0,0,0.5,0, 30,0,0.5,0, 120,0.3,0.5,0, 200,1,0.5,0, 255,0.7,0.5,0]}"#,
            None,
            std::path::Path::new("t"),
        )
        .unwrap();
        let mapping = BinMapping { min: 0.0, max: 255.0 };
        let fine = Classifier::new(&tf, [0.0, 255.0], ValueScale::default(), &mapping, 0.5, 1.0);
        let want = Classifier::new(&tf, [0.0, 255.0], ValueScale::default(), &mapping, 2.0, 1.0);
        let got = fine.coarser(4);
        assert_eq!(got.sample_distance(), 2.0);
        assert_eq!(got.bins(), want.bins());
        assert_eq!(got.visible_prefix, want.visible_prefix);
        for e in 0..LUT_SIZE {
            for c in 0..4 {
                assert!((got.lut[e][c] - want.lut[e][c]).abs() < 1e-5, "entry {e} channel {c}");
            }
        }
        assert!(got.lut.iter().zip(fine.lut.iter()).any(|(g, f)| g[3] > f[3]), "opacity grows");
    }
}
