//! The one way sortfirst writes a file: every image, report, volume and store goes through here,
//! so that no output replaces what it must not and no interrupted run leaves a file behind.
//!
//! The rules, by what the output path names ([`Target::of`]):
//! - nothing yet, or a regular file (also through symlinks): written under a temporary name
//!   in the same directory and renamed over it when complete, so a reader never sees a
//!   half-written file and a failed write leaves the old file as it was;
//! - a FIFO or a character device (`/dev/null`, a terminal): written in place, never replaced
//!   (renaming over `/dev/null` would turn the system's device into a regular file);
//! - `-`: standard output; the tool's messages then go to standard error ([`claim_stdout`]);
//! - a directory, a socket, a block device, or a symlink to one of them: refused.
//!
//! Temporary files and directories are registered while they exist ([`Temporary`]), so the
//! binary's SIGINT/SIGTERM handler can remove them all ([`remove_temporaries`]) before the
//! process ends.

use crate::error::VolumeError;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};

/// Where an output path leads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Target {
    /// A new or regular file at this path (symlinks resolved): replaced atomically.
    File(PathBuf),
    /// A FIFO or character device at this path: written in place.
    Stream(PathBuf),
    /// Standard output (`-`).
    Stdout,
}

impl Target {
    /// What `path` names, or an error saying why sortfirst will not write there.
    pub fn of(path: &Path) -> Result<Target, VolumeError> {
        if path.as_os_str() == "-" {
            return Ok(Target::Stdout);
        }
        let refuse = |what: &str| VolumeError::Output {
            path: path.to_path_buf(),
            message: format!("{what}; give the path of a file to write"),
        };
        if path.file_name().is_none() {
            return Err(refuse("the path names no file"));
        }
        let link = match path.symlink_metadata() {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Target::File(path.to_path_buf())),
            Err(e) => return Err(VolumeError::io(path, e)),
        };
        let through = if link.file_type().is_symlink() { " (through a symlink)" } else { "" };
        let meta = match std::fs::metadata(path) {
            Ok(m) => m,
            Err(_) => return Err(refuse("it is a symlink to a missing file")),
        };
        let ft = meta.file_type();
        if ft.is_file() {
            // Renamed over: the file the link leads to, so that the link stays.
            let resolved = if through.is_empty() {
                path.to_path_buf()
            } else {
                std::fs::canonicalize(path).map_err(|e| VolumeError::io(path, e))?
            };
            return Ok(Target::File(resolved));
        }
        if ft.is_dir() {
            return Err(refuse(&format!("it is a directory{through}")));
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::FileTypeExt;
            if ft.is_fifo() || ft.is_char_device() {
                return Ok(Target::Stream(path.to_path_buf()));
            }
            if ft.is_socket() {
                return Err(refuse(&format!("it is a socket{through}")));
            }
            if ft.is_block_device() {
                return Err(refuse(&format!("it is a block device{through}")));
            }
        }
        Err(refuse(&format!("it is not a regular file{through}")))
    }

    /// An identity of the file this target writes, to tell whether two output paths name the
    /// same file: the device and inode of an existing file, else the path of a file still to
    /// be created with its directory resolved.
    pub fn identity(&self) -> Option<Identity> {
        let path = match self {
            Target::Stdout => return Some(Identity::Stdout),
            Target::File(p) | Target::Stream(p) => p,
        };
        #[cfg(unix)]
        if let Ok(m) = std::fs::metadata(path) {
            use std::os::unix::fs::MetadataExt;
            return Some(Identity::Inode(m.dev(), m.ino()));
        }
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let dir = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
        Some(Identity::Path(dir.join(path.file_name()?)))
    }
}

/// What two output paths are compared by ([`Target::identity`]).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Identity {
    Stdout,
    Inode(u64, u64),
    Path(PathBuf),
}

/// Errors when two of `outputs` (flag, path) name the same file: the later write would replace
/// the earlier one. Also checks each path with [`Target::of`].
pub fn check_distinct<'a>(outputs: impl IntoIterator<Item = (&'a str, &'a Path)>) -> Result<(), VolumeError> {
    let mut seen: std::collections::HashMap<Identity, (&str, &Path)> = std::collections::HashMap::new();
    for (flag, path) in outputs {
        let Some(id) = Target::of(path)?.identity() else { continue };
        if let Some((other, other_path)) = seen.get(&id) {
            return Err(VolumeError::Output {
                path: path.to_path_buf(),
                message: format!(
                    "{flag} and {other} ({}) name the same file, so one would replace the other; give each its own path",
                    other_path.display()
                ),
            });
        }
        seen.insert(id, (flag, path));
    }
    Ok(())
}

/// The file descriptor of the process's real standard output once [`claim_stdout`] moved the
/// messages away from it.
static STDOUT_DATA: OnceLock<File> = OnceLock::new();

/// Reserves standard output for data (an output path of `-`): from now on everything the
/// process prints to standard output goes to standard error, and [`OutputFile`]s of `-` write
/// to the original standard output. Call it before anything is printed; calling it again does
/// nothing.
pub fn claim_stdout() -> Result<(), VolumeError> {
    stdout_data().map(|_| ())
}

fn stdout_data() -> Result<&'static File, VolumeError> {
    static CLAIM: Mutex<()> = Mutex::new(());
    let _once = CLAIM.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(f) = STDOUT_DATA.get() {
        return Ok(f);
    }
    let file = take_stdout()?;
    Ok(STDOUT_DATA.get_or_init(|| file))
}

/// A new descriptor of standard output, with standard error put in its place as descriptor 1.
#[cfg(unix)]
fn take_stdout() -> Result<File, VolumeError> {
    use std::os::fd::{AsFd, AsRawFd};
    let err = |e| VolumeError::io("-", e);
    std::io::stdout().flush().map_err(err)?;
    let data = std::io::stdout().as_fd().try_clone_to_owned().map_err(err)?;
    // SAFETY: dup2 on descriptors this process owns: standard error onto standard output.
    if unsafe { libc::dup2(std::io::stderr().as_fd().as_raw_fd(), 1) } < 0 {
        return Err(err(std::io::Error::last_os_error()));
    }
    Ok(File::from(data))
}

#[cfg(not(unix))]
fn take_stdout() -> Result<File, VolumeError> {
    Err(VolumeError::Output {
        path: "-".into(),
        message: "writing to standard output is supported on Unix only; give a file path".into(),
    })
}

/// Temporary files and directories that exist now, removed by [`remove_temporaries`].
static TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// A temporary file or directory (`.NAME.tmp-HOST-PID-N`, a store's `.NAME.partial-…`) that exists
/// until its work is renamed into place. Dropped before [`Temporary::keep`], it removes the
/// path; while it lives, [`remove_temporaries`] removes it on a signal.
#[derive(Debug)]
pub struct Temporary {
    path: PathBuf,
    armed: bool,
}

impl Temporary {
    /// Registers `path`, which the caller creates next (so a signal in between removes it).
    pub fn register(path: PathBuf) -> Self {
        TEMPORARIES.lock().unwrap_or_else(|e| e.into_inner()).push(path.clone());
        Self { path, armed: true }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path was renamed into place: forget it without removing anything.
    pub fn keep(mut self) {
        self.unregister();
        self.armed = false;
    }

    fn unregister(&self) {
        let mut list = TEMPORARIES.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = list.iter().rposition(|p| *p == self.path) {
            list.swap_remove(i);
        }
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        if self.armed {
            remove_path(&self.path);
            self.unregister();
        }
    }
}

fn remove_path(path: &Path) {
    match path.symlink_metadata() {
        Ok(m) if m.is_dir() => drop(std::fs::remove_dir_all(path)),
        Ok(_) => drop(std::fs::remove_file(path)),
        Err(_) => {}
    }
}

/// Removes every temporary file and directory of the process. For a signal handler thread:
/// the process ends right after, so the registrations stay (and any thread about to register
/// one waits on the lock, which this keeps until the process exits when `hold` is set).
pub fn remove_temporaries(hold: bool) {
    let list = TEMPORARIES.lock().unwrap_or_else(|e| e.into_inner());
    for p in list.iter() {
        remove_path(p);
    }
    if hold {
        std::mem::forget(list);
    }
}

/// The temporary sibling `.NAME.KIND-HOST-PID-N` of `dest` (`KIND`: `tmp` for files, `partial`
/// for stores). The host and process name the writer, so a later run can tell a leftover of a
/// dead process on this host from the work of a live one, even on a shared file system.
pub fn temporary_sibling(dest: &Path, kind: &str) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = dest.parent().unwrap_or(Path::new(""));
    dir.join(format!(".{name}.{kind}-{}-{}-{n}", host_name(), std::process::id()))
}

/// This host's name as temporary names carry it: characters other than ASCII letters, digits,
/// `.`, `_` and `-` become `_` (so it is one path component); `unknown-host` when the system
/// gives none.
pub fn host_name() -> String {
    static NAME: OnceLock<String> = OnceLock::new();
    NAME.get_or_init(|| {
        #[cfg(unix)]
        {
            let mut buf = [0u8; 256];
            // SAFETY: the buffer is valid for its length; gethostname writes at most that many bytes.
            let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
            let len = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
            let name: String = String::from_utf8_lossy(&buf[..len])
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') { c } else { '_' })
                .collect();
            if ok && !name.is_empty() {
                return name;
            }
        }
        "unknown-host".into()
    })
    .clone()
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

/// A file being written to an output path by the rules of this module; nothing appears at a
/// replaced path until [`OutputFile::commit`].
#[derive(Debug)]
pub struct OutputFile {
    file: File,
    /// The path as given, for messages.
    named: PathBuf,
    /// For a replaced file: the temporary and the path it is renamed to.
    replace: Option<(Temporary, PathBuf)>,
}

impl OutputFile {
    /// Opens the output `path` (see the module's rules).
    pub fn create(path: &Path) -> Result<Self, VolumeError> {
        let named = path.to_path_buf();
        match Target::of(path)? {
            Target::File(dest) => {
                if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| VolumeError::io(dir, e))?;
                }
                let tmp = Temporary::register(temporary_sibling(&dest, "tmp"));
                let file = File::create(tmp.path()).map_err(|e| VolumeError::io(tmp.path(), e))?;
                Ok(Self { file, named, replace: Some((tmp, dest)) })
            }
            Target::Stream(p) => {
                let file = std::fs::OpenOptions::new().write(true).open(&p).map_err(|e| VolumeError::io(&p, e))?;
                Ok(Self { file, named, replace: None })
            }
            Target::Stdout => {
                let file = stdout_data()?.try_clone().map_err(|e| VolumeError::io("-", e))?;
                Ok(Self { file, named, replace: None })
            }
        }
    }

    /// Writes `bytes` as the whole content of the output `path`.
    pub fn write_all(path: &Path, bytes: &[u8]) -> Result<(), VolumeError> {
        let mut out = Self::create(path)?;
        out.file.write_all(bytes).map_err(|e| VolumeError::io(path, e))?;
        out.commit()
    }

    /// The open file (for a stream or standard output, not seekable).
    pub fn file(&mut self) -> &mut File {
        &mut self.file
    }

    /// Whether the file can be patched after writing.
    pub fn is_seekable(&self) -> bool {
        self.replace.is_some()
    }

    /// Flushes the file to disk and, for a replaced file, renames it into place.
    pub fn commit(self) -> Result<(), VolumeError> {
        let Self { file, named, replace } = self;
        match replace {
            Some((tmp, dest)) => {
                file.sync_all().map_err(|e| VolumeError::io(&named, e))?;
                drop(file);
                std::fs::rename(tmp.path(), &dest).map_err(|e| VolumeError::io(&dest, e))?;
                tmp.keep();
                Ok(())
            }
            None => {
                let mut file = file;
                file.flush().map_err(|e| VolumeError::io(&named, e))
            }
        }
    }
}
