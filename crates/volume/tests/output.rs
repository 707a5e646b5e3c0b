//! The one output writer: what each kind of path gets, atomic replacement, and temporaries.

use sortfirst_volume::output::{check_distinct, remove_temporaries, OutputFile, Target, Temporary};
use sortfirst_volume::VolumeError;
use std::io::Write;
use std::path::Path;

/// `remove_temporaries` removes every temporary of the process: tests that write files here
/// hold this lock so it never removes theirs mid-write.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn targets_by_what_the_path_names() {
    let dir = tempfile::tempdir().unwrap();
    let new = dir.path().join("new.png");
    assert_eq!(Target::of(&new).unwrap(), Target::File(new.clone()));
    assert_eq!(Target::of(Path::new("-")).unwrap(), Target::Stdout);
    assert_eq!(Target::of(Path::new("/dev/null")).unwrap(), Target::Stream("/dev/null".into()));
    let err = Target::of(dir.path()).unwrap_err();
    assert!(matches!(err, VolumeError::Output { .. }) && err.to_string().contains("directory"), "{err}");
    let sock = dir.path().join("sock");
    let _l = std::os::unix::net::UnixListener::bind(&sock).unwrap();
    assert!(Target::of(&sock).unwrap_err().to_string().contains("socket"));
    let dangling = dir.path().join("dangling");
    std::os::unix::fs::symlink(dir.path().join("missing"), &dangling).unwrap();
    assert!(Target::of(&dangling).unwrap_err().to_string().contains("symlink to a missing file"));
}

#[test]
fn a_regular_file_is_replaced_only_on_commit() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.json");
    std::fs::write(&path, "old").unwrap();
    {
        let mut out = OutputFile::create(&path).unwrap();
        out.write_all(b"half").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old", "nothing replaced before commit");
        // Dropped without commit: an error on the way.
    }
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
    assert_eq!(entries(dir.path()), ["a.json"], "the temporary is gone");
    OutputFile::write_all(&path, b"new").unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
    assert_eq!(entries(dir.path()), ["a.json"]);
}

#[test]
fn outputs_naming_one_file_are_told_apart_from_distinct_ones() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.png");
    let dotted = dir.path().join(".").join("a.png");
    let b = dir.path().join("b.png");
    assert!(check_distinct([("-o", a.as_path()), ("--stats", b.as_path())]).is_ok());
    let err = check_distinct([("-o", a.as_path()), ("--stats", dotted.as_path())]).unwrap_err();
    assert!(err.to_string().contains("-o") && err.to_string().contains("same file"), "{err}");
    std::fs::write(&a, "x").unwrap();
    let hard = dir.path().join("hard.png");
    std::fs::hard_link(&a, &hard).unwrap();
    assert!(
        check_distinct([("-o", a.as_path()), ("--stats", hard.as_path())]).is_err(),
        "a hard link is the same file"
    );
}

#[test]
fn registered_temporaries_are_removed_on_demand_and_kept_ones_are_not() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join(".f.tmp");
    let sub = dir.path().join(".d.partial");
    let kept = dir.path().join("kept");
    let t1 = Temporary::register(file.clone());
    std::fs::write(&file, "x").unwrap();
    let t2 = Temporary::register(sub.clone());
    std::fs::create_dir_all(sub.join("c/0")).unwrap();
    let t3 = Temporary::register(kept.clone());
    std::fs::write(&kept, "renamed into place").unwrap();
    t3.keep();
    remove_temporaries(false);
    assert!(!file.exists() && !sub.exists(), "temporaries removed");
    assert!(kept.exists(), "a kept path is not a temporary any more");
    drop((t1, t2));
}
