//! The sample-batch kernels and their choice at run time.
//!
//! A batch is [`LANES`] consecutive samples of one ray: positions, cells, trilinear values and
//! table entries, computed for all lanes at once before the batch is composited in order. Two
//! kernels compute it, with the same operations in the same order (no fused multiply-add: Rust
//! never contracts `a * b + c`, and the kernels do not ask for it), so they give the same
//! entries, and hence the same images, bit for bit:
//! - [`Scalar`]: lane by lane, any CPU;
//! - `Avx2` (x86-64): eight lanes per instruction, on CPUs with AVX2, FMA, BMI1/2, LZCNT and
//!   POPCNT (x86-64-v3: Intel Haswell, AMD Zen and newer).
//!
//! The build targets the baseline CPU, so one binary runs everywhere: the kernel is chosen once
//! per process ([`Simd::selected`], in `sortfirst_volume::simd`, which bricking's reductions
//! share: the best the CPU has, unless `SORTFIRST_SIMD` says otherwise). For the intrinsics to inline, the code that calls a kernel must itself be
//! compiled for its instruction set: the ray march is generic over a [`Kernel`], and each tile
//! of rays (and each span of samples, which stays out of line as before) runs inside
//! [`Kernel::call`], a function compiled with the kernel's target features.

use super::field::Field;
use super::ray::Ray;
use crate::classify::Classifier;
pub use sortfirst_volume::simd::{Simd, SimdMode};
use sortfirst_volume::Scalar as Sample;

/// Samples per batch: eight `f32` fill an AVX2 register.
pub(super) const LANES: usize = 8;

/// A kernel: a zero-sized type whose value proves the CPU can run it.
pub(crate) trait Kernel: Copy + Send + Sync {
    /// Runs `f` in a function of its own, compiled for the kernel's instruction set, so that
    /// what `f` inlines (the march, the batches and their intrinsics) is too. (A closure would
    /// not do: LLVM may leave a large one out of line, compiled without the features.)
    fn call<F: KernelFn>(self, f: F) -> F::Output;

    /// The table entries of the samples `k .. k + LANES` of `ray` (`t = k * dt`): what
    /// [`Field::sample`] and [`Classifier::index`] give lane by lane; and a bit per lane whose
    /// entry has non-zero opacity.
    fn entries<T: Voxel>(self, field: &Field<T>, ray: &Ray, cls: &Classifier, k: u32, dt: f32) -> ([u32; LANES], u32);
}

/// A computation generic over the kernel, which [`Kernel::call`] runs compiled for it.
pub(crate) trait KernelFn {
    type Output;
    /// The computation. Every implementation is `#[inline(always)]`, so that it is compiled
    /// inside [`Kernel::call`].
    fn run<K: Kernel>(self, kernel: K) -> Self::Output;
}

/// Runs `f` with the kernel `simd`, inside [`Kernel::call`].
///
/// # Panics
/// If the CPU cannot run `simd` ([`Simd::is_available`]).
#[inline(always)]
pub(crate) fn dispatch<F: KernelFn>(simd: Simd, f: F) -> F::Output {
    match simd {
        Simd::Scalar => Scalar.call(f),
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => Avx2::new().expect("the AVX2 kernel is chosen only where the CPU has AVX2").call(f),
        #[cfg(not(target_arch = "x86_64"))]
        Simd::Avx2 => panic!("the AVX2 kernel is chosen only where the CPU has AVX2"),
    }
}

/// The kernel for any CPU.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Scalar;

impl Kernel for Scalar {
    #[inline(never)]
    fn call<F: KernelFn>(self, f: F) -> F::Output {
        f.run(self)
    }

    #[inline(always)]
    fn entries<T: Voxel>(self, field: &Field<T>, ray: &Ray, cls: &Classifier, k: u32, dt: f32) -> ([u32; LANES], u32) {
        let mut e = [0u32; LANES];
        let mut visible = 0;
        for (l, e) in e.iter_mut().enumerate() {
            *e = cls.index(field.sample(field.position(ray, (k + l as u32) as f32 * dt))) as u32;
            visible |= u32::from(cls.entry(*e as usize)[3] > 0.0) << l;
        }
        (e, visible)
    }
}

/// The AVX2 kernel; a value exists only where the CPU has the features it is compiled with.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    pub(super) fn new() -> Option<Avx2> {
        Simd::Avx2.is_available().then_some(Avx2(()))
    }
}

/// [`Kernel::call`] of [`Avx2`]: x86-64-v3's features, those [`Simd::Avx2`] stands for.
///
/// # Safety
/// The CPU has those features.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
#[inline(never)]
unsafe fn call_avx2<F: KernelFn>(kernel: Avx2, f: F) -> F::Output {
    f.run(kernel)
}

#[cfg(target_arch = "x86_64")]
impl Kernel for Avx2 {
    #[inline(always)]
    fn call<F: KernelFn>(self, f: F) -> F::Output {
        // SAFETY: an `Avx2` exists only where the CPU has the features (`Avx2::new`).
        unsafe { call_avx2(self, f) }
    }

    #[inline(always)]
    fn entries<T: Voxel>(self, field: &Field<T>, ray: &Ray, cls: &Classifier, k: u32, dt: f32) -> ([u32; LANES], u32) {
        if field.g.offsets_fit_i32 && k < (i32::MAX as u32) - LANES as u32 {
            // SAFETY: `self` proves the CPU has AVX2; offsets and indices fit `i32` (checked).
            unsafe { entries_avx2(field, ray, cls, k, dt) }
        } else {
            Scalar.entries(field, ray, cls, k, dt)
        }
    }
}

/// [`Kernel::entries`] with AVX2: the same operations in the same order as [`Scalar`], eight
/// lanes at a time, so the entries are the same bit for bit.
///
/// # Safety
/// The CPU has AVX2; the block has under 2^31 voxels and `k + LANES < 2^31`. Called where it
/// inlines into [`Kernel::call`] of [`Avx2`], so that the intrinsics inline too.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn entries_avx2<T: Voxel>(
    field: &Field<T>,
    ray: &Ray,
    cls: &Classifier,
    k: u32,
    dt: f32,
) -> ([u32; LANES], u32) {
    use std::arch::x86_64::*;
    let g = field.g;
    // `(k + lane) as f32`: the indices are below 2^31, where the `i32` conversion rounds the same.
    let kl = _mm256_add_epi32(_mm256_set1_epi32(k as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    let t = _mm256_mul_ps(_mm256_cvtepi32_ps(kl), _mm256_set1_ps(dt));
    let mut cell = [_mm256_setzero_si256(); 3];
    let mut frac = [_mm256_setzero_ps(); 3];
    for a in 0..3 {
        // As `cell_and_fraction`: `max`/`min` return their second operand unless the first is
        // larger/smaller, as the comparisons there do.
        let x = _mm256_add_ps(_mm256_set1_ps(field.ol[a]), _mm256_mul_ps(_mm256_set1_ps(ray.d[a]), t));
        let x = _mm256_min_ps(_mm256_max_ps(x, _mm256_setzero_ps()), _mm256_set1_ps(g.lim[a]));
        cell[a] = _mm256_min_epi32(_mm256_cvttps_epi32(x), _mm256_set1_epi32(g.max_cell[a] as i32));
        frac[a] = _mm256_sub_ps(x, _mm256_cvtepi32_ps(cell[a]));
    }
    // The block has under 2^31 voxels: offsets fit `i32`.
    let base = _mm256_add_epi32(
        cell[0],
        _mm256_add_epi32(
            _mm256_mullo_epi32(cell[1], _mm256_set1_epi32(g.sx as i32)),
            _mm256_mullo_epi32(cell[2], _mm256_set1_epi32(g.sxy as i32)),
        ),
    );
    let mut at = [0u32; LANES];
    _mm256_storeu_si256(at.as_mut_ptr().cast(), base);
    // Every lane's `at` is the first voxel of a cell of the stored block (clamped above) and the
    // four row offsets are those of the cell's corners: what `Voxel::row_pair` needs.
    let (sx, sxy) = (g.sx, g.sxy);
    let [c000, c100] = T::row_pair(field.data, &at, 0, false);
    let [c010, c110] = T::row_pair(field.data, &at, sx, false);
    let [c001, c101] = T::row_pair(field.data, &at, sxy, false);
    let [c011, c111] = T::row_pair(field.data, &at, sxy + sx, true);
    let lerp = |a, b, f| _mm256_add_ps(a, _mm256_mul_ps(f, _mm256_sub_ps(b, a)));
    let c00 = lerp(c000, c100, frac[0]);
    let c10 = lerp(c010, c110, frac[0]);
    let c01 = lerp(c001, c101, frac[0]);
    let c11 = lerp(c011, c111, frac[0]);
    let c0 = lerp(c00, c10, frac[1]);
    let c1 = lerp(c01, c11, frac[1]);
    let entries = cls.index_lanes(lerp(c0, c1, frac[2]));
    let mut e = [0u32; LANES];
    // `e` holds eight `u32`: one 256-bit store.
    _mm256_storeu_si256(e.as_mut_ptr().cast(), entries);
    (e, cls.visible_lanes(entries))
}

/// The stored sample types, with how a batch of lanes loads its cells' corners.
pub(crate) trait Voxel: Sample {
    /// Per lane `l`, voxels `at[l] + off` and `at[l] + off + 1` of `data`, as floats
    /// (`to_f32`).
    ///
    /// # Safety
    /// The CPU has AVX2. Every `at[l]` is the first voxel of a cell of `data` (a stored block of
    /// at least 2 voxels per axis) and `off` one of the cell's row offsets: 0, `sx`, `sx * sy`,
    /// or `sx * sy + sx` with `last_row` set.
    #[cfg(target_arch = "x86_64")]
    unsafe fn row_pair(data: &[Self], at: &[u32; LANES], off: usize, last_row: bool) -> [lanes::__m256; 2];
}

/// Helpers of the AVX2 loads.
///
/// # Safety
/// Every function here needs a CPU with AVX2.
#[cfg(target_arch = "x86_64")]
mod lanes {
    pub use std::arch::x86_64::*;

    /// Per lane `l`, the 32 bits at `p + at[l] * SCALE` bytes: eight loads (a gather
    /// instruction is slower on some CPUs, AMD Zen 1 among them).
    ///
    /// # Safety
    /// The CPU has AVX2; every lane's four bytes are inside one allocation.
    #[inline(always)]
    pub unsafe fn words<const SCALE: usize>(p: *const u8, at: &[u32; 8]) -> __m256i {
        let w = |l: usize| p.add(at[l] as usize * SCALE).cast::<i32>().read_unaligned();
        _mm256_setr_epi32(w(0), w(1), w(2), w(3), w(4), w(5), w(6), w(7))
    }

    /// Converts integer lanes to floats.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[inline(always)]
    pub unsafe fn float(v: __m256i) -> __m256 {
        _mm256_cvtepi32_ps(v)
    }
}

impl Voxel for u8 {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row_pair(data: &[u8], at: &[u32; LANES], off: usize, last_row: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let byte = _mm256_set1_epi32(0xff);
        if last_row {
            // The farthest corner ends the block: read the word ending with the pair.
            let w = words::<1>(data.as_ptr().add(off - 2), at);
            [float(_mm256_and_si256(_mm256_srli_epi32::<16>(w), byte)), float(_mm256_srli_epi32::<24>(w))]
        } else {
            // Another row follows (`sx, sy >= 2`): the word starting with the pair is inside.
            let w = words::<1>(data.as_ptr().add(off), at);
            [float(_mm256_and_si256(w, byte)), float(_mm256_and_si256(_mm256_srli_epi32::<8>(w), byte))]
        }
    }
}

impl Voxel for u16 {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row_pair(data: &[u16], at: &[u32; LANES], off: usize, _: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let w = words::<2>(data.as_ptr().add(off).cast(), at);
        [float(_mm256_and_si256(w, _mm256_set1_epi32(0xffff))), float(_mm256_srli_epi32::<16>(w))]
    }
}

impl Voxel for i16 {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row_pair(data: &[i16], at: &[u32; LANES], off: usize, _: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let w = words::<2>(data.as_ptr().add(off).cast(), at);
        [float(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w))), float(_mm256_srai_epi32::<16>(w))]
    }
}

impl Voxel for f32 {
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn row_pair(data: &[f32], at: &[u32; LANES], off: usize, _: bool) -> [lanes::__m256; 2] {
        use lanes::*;
        let p = data.as_ptr().add(off).cast::<u8>();
        [_mm256_castsi256_ps(words::<4>(p, at)), _mm256_castsi256_ps(words::<4>(p.add(4), at))]
    }
}

#[cfg(test)]
mod tests {
    use super::super::field::FieldGeometry;
    use super::*;
    use glam::Vec3;

    #[test]
    fn simd_mode_parses_the_documented_values_only() {
        assert_eq!(SimdMode::from_env_value(None), Some(SimdMode::Auto));
        assert_eq!(SimdMode::from_env_value(Some("auto")), Some(SimdMode::Auto));
        assert_eq!(SimdMode::from_env_value(Some("scalar")), Some(SimdMode::Only(Simd::Scalar)));
        assert_eq!(SimdMode::from_env_value(Some("avx2")), Some(SimdMode::Only(Simd::Avx2)));
        for bad in ["", "AVX2", "sse", "avx512", " scalar"] {
            assert_eq!(SimdMode::from_env_value(Some(bad)), None, "{bad:?}");
        }
        assert_eq!(SimdMode::Only(Simd::Scalar).kernel(), Some(Simd::Scalar));
        assert_eq!(SimdMode::Auto.kernel(), Some(Simd::best()));
        assert_eq!(SimdMode::Only(Simd::Avx2).kernel().is_some(), Simd::Avx2.is_available());
    }

    /// A tiny deterministic generator for the test cases.
    struct Lcg(u64);

    impl Lcg {
        /// Uniform in `[lo, hi)`.
        fn next(&mut self, lo: f32, hi: f32) -> f32 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((self.0 >> 40) as f32 / (1u64 << 24) as f32)
        }
    }

    /// `Kernel::entries` of `kernel` against `Field::sample` and `Classifier::index` sample by
    /// sample, bit for bit, for bricks of every voxel type, rays starting inside and outside the
    /// bricks (so clamping happens) and samples in the farthest cells (where the byte loads read
    /// up to the last voxel).
    fn check_entries<T: Voxel, K: Kernel>(kernel: K, values: impl Fn(f32) -> T, max: f32) {
        use sortfirst_scene::TransferFunction;
        use sortfirst_volume::{BrickedVolume, Volume};
        let dims = [23, 19, 17];
        let mut rng = Lcg(7);
        let data: Vec<T> = (0..dims.iter().product::<usize>()).map(|_| values(rng.next(0.0, max))).collect();
        let vol = Volume::from_vec(dims, [1.0, 1.2, 0.8], data).unwrap();
        let text = format!(
            r#"{{"RGBPoints":[0,0,0,1, {max},1,1,1],"Points":[0,0,0.5,0, {h},0,0.5,0, {max},0.7,0.5,0]}}"#,
            h = max * 0.4
        );
        let tf = TransferFunction::from_json_str(&text, None, std::path::Path::new("test")).unwrap();
        for brick_size in [8, 16] {
            let bv = BrickedVolume::from_volume(&vol, brick_size).unwrap();
            let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.37, 1.0);
            for brick in bv.bricks() {
                let geometry = FieldGeometry::new(brick);
                let data = T::slice(&brick.data).unwrap();
                for _ in 0..200 {
                    let o = Vec3::new(rng.next(-30.0, 50.0), rng.next(-30.0, 50.0), rng.next(-30.0, 50.0));
                    let d = Vec3::new(rng.next(-1.0, 1.0), rng.next(-1.0, 1.0), rng.next(-1.0, 1.0));
                    let ray = Ray::new(o, d, d.normalize());
                    let field = Field { data, g: &geometry, ol: o - geometry.slo };
                    let k = rng.next(0.0, 300.0) as u32;
                    let (entries, visible) = kernel.entries(&field, &ray, &cls, k, 0.37);
                    for (l, &e) in entries.iter().enumerate() {
                        let p = field.position(&ray, (k + l as u32) as f32 * 0.37);
                        let want = cls.index(field.sample(p));
                        assert_eq!(e as usize, want, "lane {l} at {p}");
                        assert_eq!(visible >> l & 1 == 1, cls.entry(want)[3] > 0.0, "lane {l} at {p}");
                    }
                }
                // The farthest cell of the block, reached exactly.
                let far = geometry.lim + geometry.slo;
                let ray = Ray::new(far, Vec3::ONE, Vec3::ONE.normalize());
                let field = Field { data, g: &geometry, ol: far - geometry.slo };
                let (entries, _) = kernel.entries(&field, &ray, &cls, 0, 0.37);
                assert_eq!(entries[0] as usize, cls.index(field.sample(field.position(&ray, 0.0))));
            }
        }
    }

    fn check_every_type<K: Kernel>(kernel: K) {
        check_entries(kernel, |v| v as u8, 255.0);
        check_entries(kernel, |v| v as u16, 4095.0);
        check_entries(kernel, |v| (v - 1000.0) as i16, 3000.0);
        check_entries(kernel, |v| v, 1.0);
    }

    #[test]
    fn lane_entries_equal_sample_by_sample_entries() {
        check_every_type(Scalar);
        #[cfg(target_arch = "x86_64")]
        match Avx2::new() {
            Some(k) => check_every_type(k),
            None => eprintln!("skipped the AVX2 kernel: this CPU lacks AVX2 (or FMA, BMI1/2, LZCNT, POPCNT)"),
        }
    }
}
