//! The session store: the directory of named sessions the appliance keeps (`serve`'s
//! `--sessions` root). A name is a session when its directory holds a manifest; nothing else
//! under the root is listed, opened or deleted.

use super::{SessionError, MANIFEST};
use std::path::{Path, PathBuf};

/// Whether `dir` holds a session (its manifest).
pub fn is_session(dir: &Path) -> bool {
    dir.join(MANIFEST).exists()
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("no session `{name}` in {}", root.display())]
    NoSuchSession { name: String, root: PathBuf },
    #[error(transparent)]
    Session(#[from] SessionError),
}

/// Named sessions under one root directory.
#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
}

impl Store {
    /// The store at `root`, created if missing.
    pub fn new(root: PathBuf) -> Result<Self, SessionError> {
        std::fs::create_dir_all(&root).map_err(|e| SessionError::io(&root, e))?;
        Ok(Store { root })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Where the session `name` lives (whether or not it exists yet).
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    pub fn exists(&self, name: &str) -> bool {
        is_session(&self.path(name))
    }

    /// The sessions' names, sorted.
    pub fn list(&self) -> Result<Vec<String>, SessionError> {
        let rd = std::fs::read_dir(&self.root).map_err(|e| SessionError::io(&self.root, e))?;
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| is_session(&e.path()))
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        names.sort();
        Ok(names)
    }

    /// The session last added to (its capture log, else its manifest, written last), if any.
    pub fn newest(&self) -> Result<Option<String>, SessionError> {
        let written = |name: &String| {
            let dir = self.path(name);
            [dir.join(super::LOG), dir.join(MANIFEST)]
                .iter()
                .find_map(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
        };
        Ok(self.list()?.into_iter().max_by_key(|n| (written(n), n.clone())))
    }

    /// A name for a new session started at `unix_secs` (UTC): `YYYYMMDD-HHMMSS`, with `-2`,
    /// `-3`, … when that is taken. Such names sort as their sessions were started.
    pub fn dated_name(&self, unix_secs: u64) -> String {
        let (days, secs) = (unix_secs / 86_400, unix_secs % 86_400);
        let (y, m, d) = civil_from_days(days);
        let base = format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", secs / 3600, secs / 60 % 60, secs % 60);
        let taken = |n: &str| self.path(n).exists();
        if !taken(&base) {
            return base;
        }
        (2u32..).map(|i| format!("{base}-{i}")).find(|n| !taken(n)).unwrap_or(base)
    }

    /// Deletes the session `name` and everything in it.
    pub fn delete(&self, name: &str) -> Result<(), StoreError> {
        if !self.exists(name) {
            return Err(StoreError::NoSuchSession { name: name.to_owned(), root: self.root.clone() });
        }
        let dir = self.path(name);
        std::fs::remove_dir_all(&dir).map_err(|e| StoreError::Session(SessionError::io(&dir, e)))
    }
}

/// The proleptic Gregorian (year, month, day) of `days` since 1970-01-01 (Howard Hinnant's
/// `civil_from_days`, for days ≥ 0).
fn civil_from_days(days: u64) -> (u64, u64, u64) {
    let z = days + 719_468;
    let era = z / 146_097;
    let doe = z % 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + u64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::Rect;
    use crate::session::{Manifest, Session};

    #[test]
    fn the_store_lists_and_deletes_only_sessions() {
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::new(tmp.path().join("sessions")).unwrap();
        assert_eq!(store.list().unwrap(), Vec::<String>::new());
        let bx = Rect { x: 10, y: 10, w: 32, h: 32 };
        for name in ["b", "a"] {
            Session::create(&store.path(name), Manifest::for_camera(64, 64, bx, None, "test".into())).unwrap();
        }
        // A stray directory and a file are not sessions.
        std::fs::create_dir_all(store.path("stray")).unwrap();
        std::fs::write(store.path("notes.txt"), "x").unwrap();
        assert_eq!(store.list().unwrap(), vec!["a".to_string(), "b".to_string()]);
        assert!(store.exists("a") && !store.exists("stray") && !store.exists("missing"));
        assert_eq!(Session::open(&store.path("a")).unwrap().manifest.probe_box, Some(bx));
        assert!(matches!(store.delete("stray"), Err(StoreError::NoSuchSession { .. })));
        assert!(store.path("stray").exists(), "a directory that is no session is left alone");
        store.delete("a").unwrap();
        assert!(!store.path("a").exists());
        assert_eq!(store.list().unwrap(), vec!["b".to_string()]);
        let e = store.delete("a").unwrap_err().to_string();
        assert!(e.contains("no session `a`"), "{e}");
    }

    #[test]
    fn dated_names_follow_the_calendar_and_never_collide() {
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::new(tmp.path().to_owned()).unwrap();
        assert_eq!(store.dated_name(0), "19700101-000000");
        // 2000-02-29 (a leap day of a century year) at 23:59:59, and 2026-12-20 20:03:55.
        assert_eq!(store.dated_name(951_868_799), "20000229-235959");
        assert_eq!(store.dated_name(1_797_797_035), "20261220-200355");
        // Every day of 1970-2100 follows the one before: the day count matches a walk of the
        // calendar month by month.
        let mut days = 0u64;
        for y in 1970..2100u64 {
            for m in 1..=12u64 {
                let leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
                let len = [31, if leap { 29 } else { 28 }, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31][m as usize - 1];
                for d in 1..=len {
                    assert_eq!(civil_from_days(days), (y, m, d));
                    days += 1;
                }
            }
        }
        let bx = Rect { x: 10, y: 10, w: 32, h: 32 };
        let first = store.dated_name(60);
        Session::create(&store.path(&first), Manifest::for_camera(64, 64, bx, None, "t".into())).unwrap();
        assert_eq!(store.dated_name(60), format!("{first}-2"));
        assert_eq!(store.newest().unwrap().as_deref(), Some(first.as_str()));
    }
}
