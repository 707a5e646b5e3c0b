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
    assert!(left[0].join("0/c/0/0/0").is_file(), "the first chunk layer was written");
    assert!(!left[0].join("zarr.json").exists());
    assert!(BrickStore::open(&left[0]).is_err());

    // The next convert to the same destination removes it (its process is gone) and says so.
    let summary =
        convert_generated(GeneratorKind::Cloud, [9, 9, 9], ScalarType::U8, None, &out, 8, Codec::Zstd, &mut |_, _| {})
            .unwrap();
    assert_eq!(summary.stale_partials.len(), 1, "{:?}", summary.stale_partials);
    let p = &summary.stale_partials[0];
    assert!(p.removed && p.path == left[0], "{p:?}");
    assert!(p.why.contains(&format!("process {} on this host is gone", child.id())), "{p:?}");
    assert_eq!(leftovers(dir.path()), vec![out]);
}

/// This host's name as the store crate writes it into temporary names.
fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length.
    assert_eq!(unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) }, 0);
    let len = buf.iter().position(|&b| b == 0).unwrap();
    let name = String::from_utf8(buf[..len].to_vec()).unwrap();
    assert!(name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')), "{name}");
    name
}

/// A pid no process can have: above the kernel's limit.
fn dead_pid() -> u64 {
    let max: u64 = std::fs::read_to_string("/proc/sys/kernel/pid_max").unwrap().trim().parse().unwrap();
    max + 1
}

/// Leftovers of dead processes on this host are removed; those of other hosts, of live
/// processes, of older versions (no host in the name) and of other destinations are left.
#[test]
fn convert_removes_the_partials_of_dead_processes_on_this_host_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vol.zarr");
    let host = host_name();
    let dead = dir.path().join(format!(".vol.zarr.partial-{host}-{}-3", dead_pid()));
    let live = dir.path().join(format!(".vol.zarr.partial-{host}-{}-0", std::process::id()));
    let other_host = dir.path().join(format!(".vol.zarr.partial-other-node-7-{}-0", dead_pid()));
    let old_style = dir.path().join(format!(".vol.zarr.partial-{}-0", dead_pid()));
    let other_dest = dir.path().join(format!(".other.zarr.partial-{host}-{}-0", dead_pid()));
    for d in [&dead, &live, &other_host, &old_style, &other_dest] {
        std::fs::create_dir_all(d.join("c/0/0")).unwrap();
        std::fs::write(d.join("c/0/0/0"), b"chunk").unwrap();
    }
    let summary =
        convert_generated(GeneratorKind::Shells, [9, 9, 9], ScalarType::U8, None, &out, 4, Codec::Zstd, &mut |_, _| {})
            .unwrap();
    let report: Vec<(&Path, bool)> = summary.stale_partials.iter().map(|p| (p.path.as_path(), p.removed)).collect();
    let mut want = vec![
        (dead.as_path(), true),
        (live.as_path(), false),
        (other_host.as_path(), false),
        (old_style.as_path(), false),
    ];
    want.sort();
    assert_eq!(report, want, "{:?}", summary.stale_partials);
    assert!(!dead.exists());
    for d in [&live, &other_host, &old_style, &other_dest] {
        assert!(d.join("c/0/0/0").is_file(), "{} is left", d.display());
    }
    let why = |p: &Path| summary.stale_partials.iter().find(|s| s.path == p).unwrap().why.clone();
    assert!(why(&other_host).contains("host other-node-7"), "{}", why(&other_host));
    assert!(why(&live).contains("running"), "{}", why(&live));
    assert!(why(&old_style).contains("no host"), "{}", why(&old_style));
    assert!(BrickStore::open(&out).is_ok());
}
