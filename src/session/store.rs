//! The session store: the directory of named sessions the appliance keeps (`serve`'s
//! `--sessions` root). A name is a session when its directory holds a manifest; nothing else
//! under the root is listed, opened or deleted.

use super::{Session, SessionError, MANIFEST};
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

    pub fn open(&self, name: &str) -> Result<Session, StoreError> {
        if !self.exists(name) {
            return Err(StoreError::NoSuchSession { name: name.to_owned(), root: self.root.clone() });
        }
        Ok(Session::open(&self.path(name))?)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::Rect;
    use crate::session::Manifest;

    #[test]
    fn the_store_lists_opens_and_deletes_only_sessions() {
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
        assert_eq!(store.open("a").unwrap().manifest.probe_box, Some(bx));
        assert!(matches!(store.open("stray"), Err(StoreError::NoSuchSession { .. })));
        assert!(matches!(store.delete("stray"), Err(StoreError::NoSuchSession { .. })));
        assert!(store.path("stray").exists(), "a directory that is no session is left alone");
        store.delete("a").unwrap();
        assert!(!store.path("a").exists());
        assert_eq!(store.list().unwrap(), vec!["b".to_string()]);
        let e = store.delete("a").unwrap_err().to_string();
        assert!(e.contains("no session `a`"), "{e}");
    }
}
