//! Crash-safe file writes: write a temporary file in the same directory, fsync it, rename it over
//! the target, fsync the directory. A reader sees the old file or the new one, never a torn one.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Temporary name of `path` while it is being written.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// A temporary sibling of `path` that keeps its extension (`.tmp.NAME`), for writers that pick
/// the format by it.
pub fn temp_keeping_extension(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".tmp.{name}"))
}

/// Makes a finished temporary file durable and moves it over `path`: fsync it, rename it,
/// fsync the directory (what [`write_with`] does for a file it writes itself).
pub fn publish(tmp: &Path, path: &Path) -> io::Result<()> {
    File::open(tmp)?.sync_all()?;
    fs::rename(tmp, path)?;
    sync_dir(parent_dir(path))
}

/// Writes `path` atomically through `fill`, which gets a buffered writer.
pub fn write_with(path: &Path, fill: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>) -> io::Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
        let file = OpenOptions::new().write(true).create(true).truncate(true).open(&tmp)?;
        let mut w = BufWriter::with_capacity(1 << 16, file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        #[cfg(test)]
        fault::check(fault::Op::Write, Some(&tmp))?;
        file.sync_all()?;
        #[cfg(test)]
        fault::check(fault::Op::Sync, None)?;
        fs::rename(&tmp, path)?;
        #[cfg(test)]
        fault::check(fault::Op::Rename, None)?;
        sync_dir(parent_dir(path))
    })();
    #[cfg(test)]
    if fault::dead() {
        // The power is gone: nothing cleans up after it.
        return result;
    }
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

/// The directory holding `path`: `.` for a bare file name (whose parent is the empty path).
pub fn parent_dir(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// fsyncs a directory so that renames and new entries in it are durable.
pub fn sync_dir(dir: &Path) -> io::Result<()> {
    #[cfg(test)]
    fault::check(fault::Op::SyncDir, None)?;
    File::open(dir)?.sync_all()
}

/// A power cut injected at the n-th durable-write step, for tests: the step fails, a file
/// being written keeps only part of its bytes (what reached the disk), and every later step
/// fails too, as in a process that lost its power. Per thread, so tests run side by side.
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bare_file_name_is_written_in_the_current_directory() {
        assert_eq!(parent_dir(Path::new("light.csv")), Path::new("."));
        assert_eq!(parent_dir(Path::new("out/light.csv")), Path::new("out"));
        assert_eq!(parent_dir(Path::new("/light.csv")), Path::new("/"));
    }
}

#[cfg(test)]
pub(crate) mod fault {
    use std::cell::Cell;
    use std::io;
    use std::path::Path;

    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Op {
        Write,
        Sync,
        Rename,
        SyncDir,
        LogWrite,
        LogSync,
    }

    thread_local! {
        /// Steps left before the cut (`None`: no cut planned), and whether it happened.
        static PLAN: Cell<(Option<u64>, bool)> = const { Cell::new((None, false)) };
        static STEPS: Cell<u64> = const { Cell::new(0) };
    }

    /// Cuts the power at step `n` (0-based) from now; `None` disarms and revives.
    pub fn arm(n: Option<u64>) {
        PLAN.with(|p| p.set((n, false)));
        STEPS.with(|s| s.set(0));
    }

    pub fn dead() -> bool {
        PLAN.with(|p| p.get().1)
    }

    /// Counts a step; fails it (tearing `partial`, the file being written, to half) at the cut.
    pub fn check(_op: Op, partial: Option<&Path>) -> io::Result<()> {
        let cut = || io::Error::other("injected power cut");
        if dead() {
            return Err(cut());
        }
        let step = STEPS.with(|s| {
            let v = s.get();
            s.set(v + 1);
            v
        });
        let (plan, _) = PLAN.with(Cell::get);
        if plan == Some(step) {
            PLAN.with(|p| p.set((plan, true)));
            if let Some(path) = partial {
                let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
                std::fs::OpenOptions::new().write(true).open(path)?.set_len(len / 2)?;
            }
            return Err(cut());
        }
        Ok(())
    }
}
