//! Files written whole or not at all. Each goes to a temporary file beside
//! its destination, renamed over it once complete, so a failed or
//! interrupted run leaves any earlier file intact. The temporary files a
//! process holds are tracked: an interrupted binary calls
//! [`remove_pending`] before it exits, since a signal runs no destructors.
//! A destination that is not a regular file (a pipe, a terminal, a device)
//! is written in place: it cannot be replaced, only written to.

use std::fs::File;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use tempfile::NamedTempFile;

/// Paths of the temporary files and folders this process holds.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn pending() -> MutexGuard<'static, Vec<PathBuf>> {
    PENDING.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes every temporary file and folder still held, for a signal handler
/// that exits next: the list stays locked, so a temporary file another
/// thread would make from now on is never made.
pub fn remove_pending() {
    let mut held = pending();
    for p in held.drain(..) {
        if p.is_dir() {
            let _ = std::fs::remove_dir_all(&p);
        } else {
            let _ = std::fs::remove_file(&p);
        }
    }
    std::mem::forget(held);
}

/// A tracked temporary path, untracked when dropped (the owner removes
/// it: [`NamedTempFile`] or [`tempfile::TempDir`] do on drop).
struct Tracked(PathBuf);

/// Makes a temporary file or folder with `make` and tracks `path_of` it,
/// both under the list's lock, so [`remove_pending`] sees every one made.
fn tracked<T>(
    make: impl FnOnce() -> io::Result<T>,
    path_of: impl Fn(&T) -> &Path,
) -> io::Result<(T, Tracked)> {
    let mut held = pending();
    let made = make()?;
    let path = path_of(&made).to_owned();
    held.push(path.clone());
    Ok((made, Tracked(path)))
}

impl Drop for Tracked {
    fn drop(&mut self) {
        let mut p = pending();
        if let Some(i) = p.iter().position(|q| *q == self.0) {
            p.swap_remove(i);
        }
    }
}

/// A temporary folder removed on drop, or by [`remove_pending`].
pub struct TempDir {
    // Dropped before `_tracked`: removed, then untracked.
    dir: tempfile::TempDir,
    _tracked: Tracked,
}

impl TempDir {
    /// A new folder inside `parent`.
    pub fn new_in(parent: &Path) -> io::Result<TempDir> {
        let (dir, tracked) = tracked(|| tempfile::tempdir_in(parent), |d| d.path())?;
        Ok(TempDir {
            dir,
            _tracked: tracked,
        })
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }
}

/// An output file being written: it can be written from
/// [`Pending::create`] on, so a destination that cannot be fails before
/// the work that fills it.
pub struct Pending(Target);

enum Target {
    /// A regular file (or none yet): a temporary file renamed over it.
    Replace {
        tmp: NamedTempFile,
        dest: PathBuf,
        /// The mode the file gets: an existing destination's, else 0644.
        #[cfg(unix)]
        mode: u32,
        _tracked: Tracked,
    },
    /// Anything else that is not a folder (a pipe, a device), opened.
    InPlace(File),
}

/// The most bytes of the destination's name in a temporary file's name
/// (names are limited to 255 bytes).
const NAME_IN_TEMP: usize = 64;

impl Pending {
    /// Creates the temporary file beside `path`, and `path`'s missing
    /// folders; or opens `path` where it is neither a regular file nor a
    /// folder. A symbolic link at `path` is followed (a dangling one to
    /// where it points): its target is replaced, and the link stays.
    pub fn create(path: &Path) -> io::Result<Pending> {
        let existing = std::fs::metadata(path).ok();
        match &existing {
            Some(m) if m.is_dir() => {
                return Err(io::Error::new(io::ErrorKind::IsADirectory, "is a folder"));
            }
            Some(m) if !m.is_file() => {
                return Ok(Pending(Target::InPlace(
                    std::fs::OpenOptions::new().write(true).open(path)?,
                )));
            }
            _ => {}
        }
        let dest = match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => match std::fs::canonicalize(path) {
                Ok(d) => d,
                Err(e) if e.kind() == io::ErrorKind::NotFound => {
                    let target = std::fs::read_link(path)?;
                    path.parent().unwrap_or(Path::new("")).join(target)
                }
                Err(e) => return Err(e),
            },
            _ => path.to_owned(),
        };
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        std::fs::create_dir_all(dir).map_err(|e| {
            // "File exists" would not say which: name the file in the way.
            match dir.ancestors().find(|a| a.is_file()) {
                Some(f) => io::Error::new(
                    io::ErrorKind::NotADirectory,
                    format!("{} is a file, not a folder", f.display()),
                ),
                None => e,
            }
        })?;
        let name = dest.file_name().unwrap_or_default().to_string_lossy();
        let mut cut = name.len().min(NAME_IN_TEMP);
        while !name.is_char_boundary(cut) {
            cut -= 1;
        }
        let prefix = format!(".{}.", &name[..cut]);
        let (tmp, tracked) = tracked(
            || {
                tempfile::Builder::new()
                    .prefix(&prefix)
                    .suffix(".tmp")
                    .tempfile_in(dir)
            },
            |t| t.path(),
        )?;
        Ok(Pending(Target::Replace {
            #[cfg(unix)]
            mode: existing.map_or(0o644, |m| {
                use std::os::unix::fs::PermissionsExt;
                m.permissions().mode() & 0o7777
            }),
            tmp,
            dest,
            _tracked: tracked,
        }))
    }

    /// Writes `bytes` and renames the file over the destination (or writes
    /// them in place).
    pub fn commit(self, bytes: &[u8]) -> io::Result<()> {
        match self.0 {
            Target::InPlace(mut f) => f.write_all(bytes),
            Target::Replace {
                mut tmp,
                dest,
                #[cfg(unix)]
                mode,
                _tracked,
            } => {
                tmp.write_all(bytes)?;
                // Temporary files are private (0600); outputs are ordinary files.
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    tmp.as_file()
                        .set_permissions(std::fs::Permissions::from_mode(mode))?;
                }
                tmp.as_file().sync_all()?;
                tmp.persist(&dest).map_err(|e| e.error)?;
                Ok(())
            }
        }
    }
}

/// Fails where a [`Pending::create`] of `path` would, without keeping
/// anything: for checking a destination written only later. A destination
/// written in place (a pipe, a device) is not opened, since opening a pipe
/// waits for its reader, and closing it would end that reader's input.
pub fn probe(path: &Path) -> io::Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() && !m.is_dir() => Ok(()),
        _ => Pending::create(path).map(drop),
    }
}

/// Writes `bytes` to `path` whole or not at all (see [`Pending`]).
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    Pending::create(path)?.commit(bytes)
}

/// Whether `a` and `b` name the same existing file (through links too).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        #[cfg(unix)]
        (Ok(x), Ok(y)) => {
            use std::os::unix::fs::MetadataExt;
            (x.dev(), x.ino()) == (y.dev(), y.ino())
        }
        #[cfg(not(unix))]
        (Ok(_), Ok(_)) => std::fs::canonicalize(a).ok() == std::fs::canonicalize(b).ok(),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_path(p: &Pending) -> PathBuf {
        match &p.0 {
            Target::Replace { tmp, .. } => tmp.path().to_owned(),
            Target::InPlace(_) => panic!("not a temporary file"),
        }
    }

    #[test]
    fn a_pending_file_is_tracked_until_committed_or_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sub/x.bin");
        let p = Pending::create(&out).unwrap();
        let tmp = temp_path(&p);
        assert!(tmp.exists() && pending().contains(&tmp));
        assert!(tmp
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with(".x.bin."));
        p.commit(b"abc").unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), b"abc");
        assert!(!tmp.exists() && !pending().contains(&tmp));
        let p = Pending::create(&out).unwrap();
        let tmp = temp_path(&p);
        drop(p);
        assert!(!tmp.exists() && !pending().contains(&tmp));
        assert_eq!(std::fs::read(&out).unwrap(), b"abc");
    }

    #[test]
    fn folders_are_refused_and_links_and_modes_kept() {
        let dir = tempfile::tempdir().unwrap();
        let e = Pending::create(dir.path()).err().unwrap();
        assert_eq!(e.kind(), io::ErrorKind::IsADirectory);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let target = dir.path().join("target.bin");
            std::fs::write(&target, b"old").unwrap();
            std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o640)).unwrap();
            let link = dir.path().join("link.bin");
            std::os::unix::fs::symlink(&target, &link).unwrap();
            write(&link, b"new").unwrap();
            assert!(std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink());
            assert_eq!(std::fs::read(&target).unwrap(), b"new");
            let mode = std::fs::metadata(&target).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o640);
            assert!(same_file(&link, &target));
            assert!(!same_file(&target, &dir.path().join("missing")));
            // A dangling link: its target is made.
            let dangling = dir.path().join("dangling.bin");
            std::os::unix::fs::symlink("made.bin", &dangling).unwrap();
            write(&dangling, b"x").unwrap();
            assert_eq!(std::fs::read(dir.path().join("made.bin")).unwrap(), b"x");
            // A device is written in place, never replaced.
            write(Path::new("/dev/null"), b"nothing").unwrap();
            assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
        }
        // Long names fit in a temporary file's name.
        let long = dir.path().join(format!("{}.lsb", "é".repeat(120)));
        write(&long, b"y").unwrap();
        assert_eq!(std::fs::read(&long).unwrap(), b"y");
    }
}
