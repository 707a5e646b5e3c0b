//! The generators: determinism across slabbing and thread counts, value ranges, each volume's
//! known features, quantisation, tiny and absurd sizes, streaming to a file.

use sortfirst_volume::generate::{
    data_range, fill_slab, generate, generate_to_file, normalized_coord, quantize, quantize_slab, GeneratorKind,
};
use sortfirst_volume::{formats, ScalarType, VolumeError, VoxelData};

/// All planes of a volume of `dims`, as generator values.
fn fill(kind: GeneratorKind, dims: [usize; 3]) -> Vec<f32> {
    let mut v = vec![f32::NAN; dims[0] * dims[1] * dims[2]];
    fill_slab(kind, dims, 0..dims[2], &mut v);
    v
}

fn at(v: &[f32], dims: [usize; 3], i: usize, j: usize, k: usize) -> f32 {
    v[i + dims[0] * (j + dims[1] * k)]
}

/// FNV-1a over the values' bits.
fn fingerprint(v: &[f32]) -> u64 {
    v.iter().fold(0xcbf2_9ce4_8422_2325, |h, x| (h ^ u64::from(x.to_bits())).wrapping_mul(0x100_0000_01b3))
}

#[test]
fn names_parse_and_print() {
    for kind in GeneratorKind::ALL {
        assert_eq!(kind.name().parse::<GeneratorKind>(), Ok(kind));
        assert_eq!(kind.to_string(), kind.name());
        assert!(!kind.description().is_empty() && !kind.description().contains('\n'));
    }
    assert_eq!("Shepp_Logan".parse::<GeneratorKind>(), Ok(GeneratorKind::SheppLogan));
    let err = "smoke".parse::<GeneratorKind>().unwrap_err();
    assert!(err.contains("smoke") && err.contains("marschner-lobb"), "{err}");
}

#[test]
fn output_does_not_depend_on_slabs_or_threads() {
    let dims = [13, 9, 11];
    for kind in GeneratorKind::ALL {
        let whole = fill(kind, dims);
        assert_eq!(fingerprint(&whole), fingerprint(&fill(kind, dims)), "{kind}: two runs differ");
        let plane = dims[0] * dims[1];
        for planes in [1, 2, 5] {
            let mut joined = Vec::new();
            for z in (0..dims[2]).step_by(planes) {
                let z = z..(z + planes).min(dims[2]);
                let mut slab = vec![0.0; z.len() * plane];
                fill_slab(kind, dims, z, &mut slab);
                joined.extend(slab);
            }
            assert!(joined == whole, "{kind}: slabs of {planes} planes differ from the whole");
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        assert!(pool.install(|| fill(kind, dims)) == whole, "{kind}: one thread differs");
    }
}

/// The same bits on every machine: a change of these values changes every stored test volume.
#[test]
fn output_matches_recorded_fingerprints() {
    let dims = [19, 16, 13];
    let got: Vec<u64> = GeneratorKind::ALL.iter().map(|&k| fingerprint(&fill(k, dims))).collect();
    assert_eq!(got, RECORDED, "fingerprints (update only for an intended change of a generator)");
}

const RECORDED: [u64; 4] = [13560302097701473656, 8072166993563912735, 16044337184294489779, 5767480141493747549];

#[test]
fn values_are_in_the_unit_interval() {
    for kind in GeneratorKind::ALL {
        let v = fill(kind, [17, 12, 9]);
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{kind}");
        assert!(v.iter().any(|&x| x > 0.0), "{kind} is empty");
    }
}

#[test]
fn coordinates_span_the_cube_symmetrically() {
    assert_eq!(normalized_coord(0, 5), -1.0);
    assert_eq!(normalized_coord(2, 5), 0.0);
    assert_eq!(normalized_coord(4, 5), 1.0);
    assert_eq!(normalized_coord(0, 1), 0.0);
    assert_eq!(normalized_coord(3, 10), -normalized_coord(6, 10));
}

#[test]
fn shepp_logan_has_the_table_intensities() {
    let dims = [65, 65, 65]; // grid step 1/32, sample 32 at 0
    let v = fill(GeneratorKind::SheppLogan, dims);
    let close = |x: f32, want: f32| (x - want).abs() < 1e-6;
    // Brain: outer ellipsoid 1 plus ellipsoid 2 (-0.8).
    assert!(close(at(&v, dims, 32, 32, 32), 0.2), "centre {}", at(&v, dims, 32, 32, 32));
    assert_eq!(at(&v, dims, 0, 0, 0), 0.0, "corner");
    assert_eq!(at(&v, dims, 64, 64, 64), 0.0, "corner");
    // Skull at y = 0.875: inside ellipsoid 1 (b = 0.92), outside ellipsoid 2 (to y = 0.8556).
    assert!(close(at(&v, dims, 32, 60, 32), 1.0), "skull");
    // Ventricle (ellipsoid 3, -0.2) near (0.218, -0.031, 0).
    assert!(close(at(&v, dims, 39, 31, 32), 0.0), "ventricle {}", at(&v, dims, 39, 31, 32));
    // Ellipsoid 9 (+0.1) at (0, -0.606, 0).
    assert!(close(at(&v, dims, 32, 13, 32), 0.3), "small feature {}", at(&v, dims, 32, 13, 32));
    // Stored: the brain is round(0.2 * 255) = 51 in u8.
    let vol = generate(GeneratorKind::SheppLogan, dims, ScalarType::U8).unwrap();
    assert_eq!(vol.get(32, 32, 32), 51.0);
}

#[test]
fn marschner_lobb_matches_the_closed_form() {
    use std::f64::consts::PI;
    let rho = |x: f64, y: f64, z: f64| {
        let rho_r = (2.0 * PI * 6.0 * (PI * (x * x + y * y).sqrt() / 2.0).cos()).cos();
        (1.0 - (PI * z / 2.0).sin() + 0.25 * (1.0 + rho_r)) / (2.0 * 1.25)
    };
    for dims in [[41, 41, 41], [30, 17, 23]] {
        let v = fill(GeneratorKind::MarschnerLobb, dims);
        for (n, &x) in v.iter().enumerate() {
            let (i, j, k) = (n % dims[0], n / dims[0] % dims[1], n / (dims[0] * dims[1]));
            let p = [i, j, k].map(|c| c as f64);
            let want = rho(
                -1.0 + 2.0 * p[0] / (dims[0] - 1) as f64,
                -1.0 + 2.0 * p[1] / (dims[1] - 1) as f64,
                -1.0 + 2.0 * p[2] / (dims[2] - 1) as f64,
            );
            assert!((f64::from(x) - want).abs() < 1e-6, "({i}, {j}, {k}) of {dims:?}: {x} vs {want}");
        }
    }
    // The maximum, 1, on the axis at z = -1; the ramp makes the top plane darker than the bottom.
    let dims = [41, 41, 41];
    let v = fill(GeneratorKind::MarschnerLobb, dims);
    assert!((at(&v, dims, 20, 20, 0) - 1.0).abs() < 1e-6);
}

#[test]
fn shells_are_crossed_in_order_along_a_radius() {
    let dims = [121, 121, 121];
    let v = fill(GeneratorKind::Shells, dims);
    for (name, ray) in [
        ("+x", (60..121).map(|i| at(&v, dims, i, 60, 60)).collect::<Vec<_>>()),
        ("-y", (0..=60).rev().map(|j| at(&v, dims, 60, j, 60)).collect()),
        ("+z", (60..121).map(|k| at(&v, dims, 60, 60, k)).collect()),
    ] {
        assert_eq!(ray[0], 0.0, "{name}: centre");
        assert_eq!(*ray.last().unwrap(), 0.0, "{name}: border");
        let mut runs: Vec<f32> = ray.clone();
        runs.dedup();
        assert_eq!(runs, [0.0, 0.9, 0.0, 0.6, 0.0, 0.3, 0.0], "{name}: {ray:?}");
        // Each shell is 0.04 thick, 2.4 grid steps of 1/60: 2 or 3 samples.
        for value in [0.9, 0.6, 0.3] {
            let n = ray.iter().filter(|&&x| x == value).count();
            assert!((2..=3).contains(&n), "{name}: {n} samples of {value}");
        }
    }
}

#[test]
fn cloud_is_faint_with_an_empty_border() {
    let n = 64;
    let dims = [n, n, n];
    let v = fill(GeneratorKind::Cloud, dims);
    for a in 0..n {
        for b in 0..n {
            for (i, j, k) in [(0, a, b), (n - 1, a, b), (a, 0, b), (a, n - 1, b), (a, b, 0), (a, b, n - 1)] {
                assert_eq!(at(&v, dims, i, j, k), 0.0, "border voxel ({i}, {j}, {k})");
            }
        }
    }
    let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
    let occupied = v.iter().filter(|&&x| x > 0.0).count() as f64 / v.len() as f64;
    let max = v.iter().copied().fold(0.0, f32::max);
    assert!(mean > 0.002 && mean < 0.1, "mean {mean}");
    assert!(occupied > 0.02 && occupied < 0.5, "occupied fraction {occupied}");
    assert!(max > 0.5, "max {max}: no dense wisps");
}

#[test]
fn quantisation_follows_the_documented_table() {
    use ScalarType::*;
    assert_eq!(data_range(U8), (0.0, 255.0));
    assert_eq!(data_range(U16), (0.0, 4095.0));
    assert_eq!(data_range(I16), (-1024.0, 3071.0));
    assert_eq!(data_range(F32), (0.0, 1.0));
    for t in ScalarType::ALL {
        let (lo, hi) = data_range(t);
        assert_eq!(f64::from(quantize(0.0, t)), lo, "{t}");
        assert_eq!(f64::from(quantize(1.0, t)), hi, "{t}");
        assert_eq!(f64::from(quantize(-3.0, t)), lo, "{t} clamps below");
        assert_eq!(f64::from(quantize(7.0, t)), hi, "{t} clamps above");
    }
    assert_eq!(quantize(0.5, U8), 128.0); // 127.5 rounds up
    assert_eq!(quantize(0.2, U8), 51.0);
    assert_eq!(quantize(0.5, U16), 2048.0);
    assert_eq!(quantize(0.5, I16), 1024.0);
    assert_eq!(quantize(0.3, F32), 0.3);
    let values = [0.0, 0.25, 1.0];
    assert_eq!(quantize_slab(&values, U8), VoxelData::U8(vec![0, 64, 255]));
    assert_eq!(quantize_slab(&values, U16), VoxelData::U16(vec![0, 1024, 4095]));
    assert_eq!(quantize_slab(&values, I16), VoxelData::I16(vec![-1024, 0, 3071]));
    assert_eq!(quantize_slab(&values, F32), VoxelData::F32(values.to_vec()));
}

#[test]
fn generate_stores_the_quantised_values() {
    let dims = [9, 14, 6];
    for kind in GeneratorKind::ALL {
        let values = fill(kind, dims);
        for t in ScalarType::ALL {
            let vol = generate(kind, dims, t).unwrap();
            assert_eq!(vol.dims(), dims);
            assert_eq!(vol.spacing(), [1.0; 3]);
            assert_eq!(vol.origin(), [0.0; 3]);
            assert_eq!(vol.data(), &quantize_slab(&values, t), "{kind} {t}");
        }
    }
}

#[test]
fn tiny_dims_work() {
    for dims in [[1, 1, 1], [2, 3, 4], [1, 1, 5], [7, 1, 1], [1, 6, 1]] {
        for kind in GeneratorKind::ALL {
            for t in ScalarType::ALL {
                let vol = generate(kind, dims, t).unwrap_or_else(|e| panic!("{kind} {dims:?} {t}: {e}"));
                assert_eq!(vol.voxel_count(), dims.iter().product::<usize>());
            }
        }
    }
    // A single sample sits at the centre of the cube: the brain of the head phantom.
    let one = generate(GeneratorKind::SheppLogan, [1, 1, 1], ScalarType::U8).unwrap();
    assert_eq!(one.get(0, 0, 0), 51.0);
}

#[test]
fn absurd_sizes_are_refused_before_allocating() {
    // 2^60 samples: an allocation would abort the test process.
    let err = generate(GeneratorKind::Cloud, [1 << 20; 3], ScalarType::F32).unwrap_err();
    assert!(matches!(err, VolumeError::TooLarge { .. }), "{err}");
    for dims in [[0, 4, 4], [4, 4, (1 << 20) + 1]] {
        let err = generate(GeneratorKind::Cloud, dims, ScalarType::U8).unwrap_err();
        assert!(matches!(err, VolumeError::Invalid(_)), "{dims:?}: {err}");
    }
}

#[test]
fn streams_to_a_raw_file() {
    let dir = tempfile::tempdir().unwrap();
    let dims = [21, 10, 9];
    for t in ScalarType::ALL {
        let path = dir.path().join(format!("ml-{t}.raw"));
        let mut calls = Vec::new();
        generate_to_file(GeneratorKind::MarschnerLobb, dims, t, &path, &mut |done, total| calls.push((done, total)))
            .unwrap();
        assert_eq!(calls.last(), Some(&(9, 9)), "{t}: progress {calls:?}");
        assert!(calls.windows(2).all(|w| w[0].0 < w[1].0), "{t}: progress {calls:?}");
        let back = formats::read_volume(&path).unwrap();
        let mem = generate(GeneratorKind::MarschnerLobb, dims, t).unwrap();
        assert_eq!(back.header(), mem.header(), "{t}");
        assert_eq!(back.data(), mem.data(), "{t}");
    }
}
