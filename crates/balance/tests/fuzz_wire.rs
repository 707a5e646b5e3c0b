//! Mutation fuzzing of the balance payload decoders ([`Stage1::from_bytes`],
//! [`Stage2::from_bytes`], [`RowSplits::from_bytes`], [`Partition::from_bytes`]) and of the
//! functions that combine decoded payloads ([`rows_from_stage1`], [`partition_from_stage2`]).
//!
//! Seeds: the payloads of real staged balancing runs (a cost grid with hot spots, the previous
//! partition uniform or from an earlier frame, 3 to 8 units), encoded by their own `to_bytes`.
//! A case mutates one payload's bytes (1 to 4 byte-level mutations of
//! [`sortfirst_fuzz::mutate`]) and stands in for a corrupt message from one unit.
//!
//! The property: decoding returns `Ok` or a `DecodeError`, never panics or allocates more than
//! the bytes justify; a payload that decodes re-encodes to the same bytes; combining it with
//! the other units' honest payloads returns `Ok` or a `StageError`, and every partition that
//! comes out covers its screen exactly (every region inside it, the areas adding up).
//!
//! `SORTFIRST_FUZZ_CASES=N` runs N cases (see `docs/fuzzing.md`).

use proptest::prelude::*;
use sortfirst_balance::{
    mesh_shape, partition_from_stage2, rows_from_stage1, stage1_payload, stage2_payload, CostGrid, DecodeError,
    GridDims, Partition, RowSplits, Sat, Stage1, Stage2, StageError,
};
use sortfirst_composite::Rect;
use sortfirst_fuzz::mutate::{apply_all, mutations, At, Mutation};
use sortfirst_fuzz::{escape, fuzz, Outcome};
use std::sync::OnceLock;

#[global_allocator]
static ALLOC: sortfirst_fuzz::CappedAlloc = sortfirst_fuzz::CappedAlloc;

/// Cases in CI.
const CI_CASES: u32 = 20000;

/// One staged balancing run: the grid, the shape, and every payload as it travels.
struct Run {
    what: String,
    dims: GridDims,
    shape: Vec<usize>,
    stage1: Vec<Vec<u8>>,
    rows: Vec<u8>,
    stage2: Vec<Vec<u8>>,
    partition: Vec<u8>,
}

fn staged_run(width: usize, height: usize, prev_units: usize, units: usize, skew: bool) -> Run {
    let dims = GridDims::new(width, height, 4).expect("grid");
    let grid = CostGrid::from_fn(dims, |x, y| {
        let hot = if (x * 7 + y * 3) % 11 == 0 { 40.0 } else { 0.0 };
        if skew {
            hot + (x * x) as f32 * 0.25
        } else {
            hot + 1.0 + (y % 3) as f32
        }
    });
    let prev = Partition::uniform(width, height, &mesh_shape(prev_units, width, height));
    let shape = mesh_shape(units, width, height);
    let tables: Vec<(Rect, Sat)> = prev
        .regions()
        .into_iter()
        .map(|region| {
            let cells = dims.cells_of(region);
            (cells, Sat::new(&grid.cells_in(cells), cells.width, cells.height))
        })
        .collect();
    let s1: Vec<Stage1> = tables.iter().map(|(c, s)| stage1_payload(s, *c)).collect();
    let rows = rows_from_stage1(&s1, dims, &shape).expect("honest stage 1");
    let s2: Vec<Stage2> = tables.iter().map(|(c, s)| stage2_payload(s, *c, &rows)).collect();
    let partition = partition_from_stage2(&s2, &rows, dims, &shape).expect("honest stage 2");
    Run {
        what: format!("{width}x{height}, {prev_units} -> {units} units, skew={skew}"),
        dims,
        shape,
        stage1: s1.iter().map(Stage1::to_bytes).collect(),
        rows: rows.to_bytes(),
        stage2: s2.iter().map(Stage2::to_bytes).collect(),
        partition: partition.to_bytes(),
    }
}

fn runs() -> Vec<Run> {
    vec![
        staged_run(61, 37, 5, 6, false),
        staged_run(128, 64, 8, 8, true),
        staged_run(13, 90, 3, 4, true),
        staged_run(40, 40, 1, 3, false),
    ]
}

/// Which payload of a run a case corrupts.
#[derive(Debug, Clone, Copy)]
enum Which {
    Stage1(At),
    Rows,
    Stage2(At),
    Partition,
}

#[derive(Debug, Clone)]
struct Case {
    run: At,
    which: Which,
    mutations: Vec<Mutation>,
}

fn case() -> impl Strategy<Value = Case> {
    let which = prop_oneof![
        3 => any::<u64>().prop_map(|i| Which::Stage1(At(i))),
        1 => Just(Which::Rows),
        3 => any::<u64>().prop_map(|i| Which::Stage2(At(i))),
        2 => Just(Which::Partition),
    ];
    (any::<u64>(), which, mutations(4, false, &[])).prop_map(|(run, which, mutations)| Case {
        run: At(run),
        which,
        mutations,
    })
}

/// Every region inside the screen and the areas adding up to it (with the regions disjoint,
/// which the lines' order guarantees, that is covering it exactly), without visiting pixels: a
/// decoded partition may be 4 billion pixels wide.
fn check_partition(p: &Partition) -> Result<(), String> {
    let (w, h) = (p.width() as u128, p.height() as u128);
    let regions = p.regions();
    if regions.len() != p.shape().iter().sum::<usize>() || regions.len() != p.n_units() {
        return Err(format!("{} regions for shape {:?}", regions.len(), p.shape()));
    }
    let mut area = 0u128;
    for r in &regions {
        if (r.x0 + r.width) as u128 > w || (r.y0 + r.height) as u128 > h {
            return Err(format!("region {r:?} leaves the {w}x{h} screen"));
        }
        area += r.width as u128 * r.height as u128;
    }
    if area != w * h {
        return Err(format!("regions cover {area} pixels of {}", w * h));
    }
    for r in regions.iter().filter(|r| !r.is_empty()) {
        let u = p.unit_at(r.x0, r.y0);
        if u.map(|u| p.region(u)) != Some(*r) {
            return Err(format!("unit_at({}, {}) is {u:?}, not the unit of {r:?}", r.x0, r.y0));
        }
    }
    Ok(())
}

type Decode<T> = fn(&[u8]) -> Result<T, DecodeError>;

/// Decodes `bytes` with `decode` and checks it re-encodes to the same bytes.
fn round_trip<T>(bytes: &[u8], decode: Decode<T>, encode: fn(&T) -> Vec<u8>) -> Result<Option<T>, String> {
    match decode(bytes) {
        Ok(v) if encode(&v) == bytes => Ok(Some(v)),
        Ok(_) => Err("decodes, but re-encodes to other bytes".into()),
        Err(_) => Ok(None),
    }
}

fn decode_all<T>(payloads: &[Vec<u8>], decode: Decode<T>) -> Vec<T> {
    payloads.iter().map(|p| decode(p).expect("honest payload")).collect()
}

fn run_case(runs: &[Run], case: &Case) -> Result<Outcome, String> {
    let run = &runs[case.run.index(runs.len())];
    let (dims, shape) = (run.dims, &run.shape);
    let mut s1 = run.stage1.clone();
    let mut s2 = run.stage2.clone();
    let mut rows = run.rows.clone();
    let mut partition = run.partition.clone();
    let (slot, name) = match case.which {
        Which::Stage1(i) => {
            let i = i.index(s1.len());
            (&mut s1[i], format!("stage 1 payload {i}"))
        }
        Which::Stage2(i) => {
            let i = i.index(s2.len());
            (&mut s2[i], format!("stage 2 payload {i}"))
        }
        Which::Rows => (&mut rows, "row splits".to_string()),
        Which::Partition => (&mut partition, "partition".to_string()),
    };
    *slot = apply_all(slot, &case.mutations);
    let context = format!("{name} of {}: b\"{}\"", run.what, escape(slot));
    let fail = |e: String| format!("{e}; {context}");
    match case.which {
        Which::Stage1(_) => {
            let mut decoded = Vec::new();
            for p in &s1 {
                match round_trip(p, Stage1::from_bytes, Stage1::to_bytes).map_err(fail)? {
                    Some(d) => decoded.push(d),
                    None => return Ok(Outcome::Rejected),
                }
            }
            let Ok(new_rows) = rows_from_stage1(&decoded, dims, shape) else { return Ok(Outcome::Rejected) };
            if !new_rows.fits(dims, shape) {
                return Err(fail(format!("rows_from_stage1 gave lines {:?} that do not fit", new_rows.bounds())));
            }
            // The honest units' stage 2 for the lines the corrupt stage 1 moved.
            let honest = decode_all(&run.stage2, Stage2::from_bytes);
            combined(partition_from_stage2(&honest, &new_rows, dims, shape)).map_err(fail)
        }
        Which::Rows => {
            let Some(r) = round_trip(&rows, RowSplits::from_bytes, RowSplits::to_bytes).map_err(fail)? else {
                return Ok(Outcome::Rejected);
            };
            let honest = decode_all(&run.stage2, Stage2::from_bytes);
            combined(partition_from_stage2(&honest, &r, dims, shape)).map_err(fail)
        }
        Which::Stage2(_) => {
            let r = RowSplits::from_bytes(&run.rows).expect("honest rows");
            let mut decoded = Vec::new();
            for p in &s2 {
                match round_trip(p, Stage2::from_bytes, Stage2::to_bytes).map_err(fail)? {
                    Some(d) => decoded.push(d),
                    None => return Ok(Outcome::Rejected),
                }
            }
            combined(partition_from_stage2(&decoded, &r, dims, shape)).map_err(fail)
        }
        Which::Partition => match round_trip(&partition, Partition::from_bytes, Partition::to_bytes).map_err(fail)? {
            Some(p) => check_partition(&p).map(|()| Outcome::Accepted).map_err(fail),
            None => Ok(Outcome::Rejected),
        },
    }
}

/// The outcome of combining payloads into a partition, which must cover its screen.
fn combined(p: Result<Partition, StageError>) -> Result<Outcome, String> {
    match p {
        Ok(p) => check_partition(&p).map(|()| Outcome::Accepted),
        Err(_) => Ok(Outcome::Rejected),
    }
}

#[test]
fn fuzz_balance_payloads() {
    static RUNS: OnceLock<Vec<Run>> = OnceLock::new();
    let runs = RUNS.get_or_init(runs);
    fuzz("balance payloads", CI_CASES, case(), |c| run_case(runs, c));
}

// Findings: the minimised inputs the target found, each a deterministic test.

/// A stage 2 payload claiming 4 billion cell rows and as many table rows, with none of them
/// present, made the decoder reserve 128 GiB for the rows before reading the first one.
#[test]
fn finding_stage2_row_count_reserved_before_the_rows_are_read() {
    let mut bytes = vec![0x52];
    for v in [0u32, 0, 1, u32::MAX, u32::MAX] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(Stage2::from_bytes(&bytes), Err(DecodeError::Truncated { what: "grid row", needed: 4, available: 0 }));
}
