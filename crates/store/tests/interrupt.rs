//! An interrupted convert never leaves a store that looks valid: not at the final path, and not
//! under the temporary name either (its zarr.json is written last).

use sortfirst_store::{convert_generated, BrickStore, Codec};
use sortfirst_volume::generate::GeneratorKind;
use sortfirst_volume::ScalarType;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

const CHILD_ENV: &str = "SORTFIRST_STORE_KILL_TEST_OUT";

/// The entries of `dir`.
fn leftovers(dir: &Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect()
}

#[test]
fn a_panic_in_the_middle_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vol.zarr");
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        convert_generated(
            GeneratorKind::Shells,
            [40, 40, 40],
            ScalarType::U8,
            None,
            &out,
            8,
            Codec::Zstd,
            &mut |done, _| {
                if done >= 16 {
                    panic!("interrupted on purpose");
                }
            },
        )
    }));
    assert!(result.is_err(), "the convert should have panicked");
    assert!(!out.exists());
    assert!(BrickStore::open(&out).is_err());
    assert_eq!(leftovers(dir.path()), Vec::<std::path::PathBuf>::new(), "the temporary directory is removed");
}

/// Run by [`a_killed_convert_leaves_no_valid_store`] in a child process: converts, announcing
/// progress on stdout, and stalls after the second chunk layer until it is killed.
#[test]
#[ignore = "run as a child process by a_killed_convert_leaves_no_valid_store"]
fn child_convert_until_killed() {
    let Ok(out) = std::env::var(CHILD_ENV) else { return };
    convert_generated(
        GeneratorKind::Cloud,
        [48, 48, 48],
        ScalarType::U16,
        None,
        Path::new(&out),
        8,
        Codec::Zstd,
        &mut |done, _| {
            println!("PROGRESS {done}");
            std::io::stdout().flush().unwrap();
            if done >= 16 {
                std::thread::sleep(std::time::Duration::from_secs(120));
            }
        },
    )
    .unwrap();
    println!("FINISHED");
}

#[test]
fn a_killed_convert_leaves_no_valid_store() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vol.zarr");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["child_convert_until_killed", "--exact", "--ignored", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, &out)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut seen = Vec::new();
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        // libtest's "test child_convert_until_killed ... " may precede the first line.
        assert!(!line.contains("FINISHED"), "the child finished before it was killed");
        if let Some(at) = line.find("PROGRESS") {
            seen.push(line[at..].to_string());
            if &line[at..] == "PROGRESS 16" {
                break;
            }
        }
    }
    assert_eq!(seen, ["PROGRESS 8", "PROGRESS 16"], "the child did not get to the middle");
    child.kill().unwrap();
    child.wait().unwrap();

    assert!(!out.exists(), "nothing at the final path");
    assert!(BrickStore::open(&out).is_err());
    // The killed process could not clean up: its temporary directory holds chunks but no
    // zarr.json, so neither it nor the final path opens as a store.
    let left = leftovers(dir.path());
    assert_eq!(left.len(), 1, "{left:?}");
    let name = left[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with(".vol.zarr.partial-"), "{name}");
    assert!(left[0].join("c/0/0/0").is_file(), "the first chunk layer was written");
    assert!(!left[0].join("zarr.json").exists());
    assert!(BrickStore::open(&left[0]).is_err());
}
