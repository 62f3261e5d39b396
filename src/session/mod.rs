//! The on-disk session store: what a session holds and how it is written and read back. What is
//! done with it (import, training, relighting, evaluation) is [`crate::pipeline`]'s.
//!
//! A session is a directory:
//!
//! ```text
//! manifest.json     versioned description (size, probe box, target box, transfer, …)
//! captures.log      append-only, one checksummed record per acknowledged capture (see [`log`])
//! frames/NNNNNN.plf the frames in the sensor's own form (format 2, [`packed_frame`]; format 1
//!                   sessions hold 16-bit linear PPM), band checksums in the log (see [`frame`])
//! probes/NNNNNN.ppm the probe vectors, 64 × 64 16-bit PPM whose samples are the Q16 values
//!                   (`x = v / 65535`, see [`crate::solver::fixed`])
//! lattice/NNNNNN.bin each capture's values on training's lattice, what a read of its stored
//!                   frame gives there, written as it is captured (format 2; a cache the frames
//!                   can rebuild, [`lattice`])
//! factors/          the trained prior and low-rank factors (see [`factors`])
//! ```
//!
//! A capture is written frame first (temp, fsync, rename), then its probe, then its log record
//! (append, fsync). Only a capture whose record is on disk is acknowledged; files without a
//! record are leftovers of an interrupted capture and are ignored (and overwritten by the next).

pub mod atomic;
pub mod clip_map;
pub mod codec;
pub mod factors;
pub mod frame;
pub mod frame_preview;
pub mod lattice;
pub mod log;
pub mod lp;
pub mod manifest;
pub mod packed_frame;
#[cfg(test)]
mod power_cut;
pub mod store;
pub mod truth;

use crate::base::LinearImage;
use crate::base::{PROBE_LEN, PROBE_RES};
use crate::solver::fixed::ProbeVector;
use frame::{FrameError, FrameReader};
pub use manifest::Manifest;
pub(crate) use manifest::MANIFEST;
use manifest::{read_manifest, write_manifest};
use serde::{Deserialize, Serialize};
use std::io;
use std::path::{Path, PathBuf};

/// Version of the on-disk format this build writes and reads: 2 stores frames in their sensor's
/// form ([`packed_frame`]), 1 stored 16-bit PPM frames (still read, and still written into a
/// version-1 session that is added to).
pub const FORMAT_VERSION: u32 = 2;

/// Why a session's JSON or binary file does not read.
#[derive(Debug, thiserror::Error)]
pub enum BadFile {
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    #[error("{source}: {fix}")]
    JsonFix { source: serde_json::Error, fix: &'static str },
    #[error("factors laid out as `{found}`, this build reads `{reads}`: run `probelight train` again")]
    Layout { found: String, reads: &'static str },
    #[error("{0}")]
    Prior(&'static str),
    #[error("checksum mismatch: retrain the session")]
    Checksum,
}

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error(
        "{path}: the disk is full; free space or choose another --session location (nothing acknowledged was lost)"
    )]
    DiskFull { path: PathBuf },
    #[error("session {path} was opened read-only; captures are stored by the process that opened it to write")]
    ReadOnly { path: PathBuf },
    #[error("{path} is not a probelight session (no manifest.json)")]
    NotASession { path: PathBuf },
    #[error("{path} already exists and is not empty; choose a new --session directory")]
    Exists { path: PathBuf },
    #[error("manifest {path} is unreadable: {why}")]
    BadManifest { path: PathBuf, why: BadFile },
    #[error(
        "session {path} has format version {found}; this probelight reads up to {FORMAT_VERSION}: upgrade probelight"
    )]
    NewerFormat { path: PathBuf, found: u32 },
    #[error(transparent)]
    Log(#[from] log::LogError),
    #[error(transparent)]
    Frame(#[from] FrameError),
    #[error("capture {seq}: frame is {got_w}x{got_h}, the session's frames are {want_w}x{want_h}")]
    FrameSize { seq: u32, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("capture {seq}: {source}")]
    Probe { seq: u32, source: crate::solver::fixed::NotANumber },
    #[error("session {path} has {got} captures; at least {min} are needed: capture or import more")]
    TooFewCaptures { path: PathBuf, got: usize, min: usize },
    #[error("session {path} is not trained yet: run `probelight train {path}`")]
    NotTrained { path: PathBuf },
    #[error(transparent)]
    ClipMap(#[from] clip_map::ClipDamaged),
}

impl SessionError {
    /// Maps an I/O error on `path`, telling a full disk apart.
    pub fn io(path: &Path, source: io::Error) -> Self {
        if source.kind() == io::ErrorKind::StorageFull {
            SessionError::DiskFull { path: path.to_owned() }
        } else {
            SessionError::Io { path: path.to_owned(), source }
        }
    }
}

/// Sensor settings a frame was taken with, as far as they are known.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CaptureMeta {
    pub exposure_us: Option<f64>,
    pub analogue_gain: Option<f64>,
    pub timestamp_ns: Option<u64>,
    /// The file or device the capture came from.
    pub origin: String,
}

/// One acknowledged capture, a line of `captures.log`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureRecord {
    pub seq: u32,
    pub frame: String,
    pub frame_crcs: Vec<u32>,
    pub probe: String,
    pub probe_crcs: Vec<u32>,
    /// Probe values that lay outside [0, 1] and were clamped.
    pub probe_clamped: u32,
    pub meta: CaptureMeta,
}

/// An open session.
#[derive(Debug)]
pub struct Session {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub captures: Vec<CaptureRecord>,
    /// Bytes of a torn log tail dropped on open.
    pub dropped_tail: Option<usize>,
    /// `None` when opened read-only ([`Session::open_read_only`]).
    log: Option<log::CaptureLog>,
}

const LOG: &str = "captures.log";

/// Reads and checks a session's manifest.
impl Session {
    /// Creates a new session directory (which must not exist, or be empty, or hold only what
    /// an interrupted creation left: empty `frames/` and `probes/`). The directory is built under
    /// a temporary name and renamed into place, so a power cut leaves no session or a whole one.
    pub fn create(dir: &Path, manifest: Manifest) -> Result<Self, SessionError> {
        if dir.exists() {
            if !unfinished_creation(dir)? {
                return Err(SessionError::Exists { path: dir.to_owned() });
            }
            for sub in ["frames", "probes", lattice::DIR] {
                let p = dir.join(sub);
                if p.exists() {
                    std::fs::remove_dir_all(&p).map_err(|e| SessionError::io(&p, e))?;
                }
            }
        }
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "session".into());
        let staging = dir.with_file_name(format!(".{name}.creating"));
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| SessionError::io(&staging, e))?;
        }
        for sub in ["frames", "probes", lattice::DIR] {
            let p = staging.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| SessionError::io(&p, e))?;
        }
        write_manifest(&staging, &manifest)?;
        atomic::sync_dir(&staging).map_err(|e| SessionError::io(&staging, e))?;
        // rename(2) replaces an empty directory, so an empty `dir` made by the user is fine too.
        std::fs::rename(&staging, dir).map_err(|e| SessionError::io(dir, e))?;
        if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
            atomic::sync_dir(parent).map_err(|e| SessionError::io(parent, e))?;
        }
        Self::open(dir)
    }

    /// Opens a session, dropping a torn log tail.
    pub fn open(dir: &Path) -> Result<Self, SessionError> {
        let manifest = read_manifest(dir)?;
        let (log, opened) = log::CaptureLog::open::<CaptureRecord>(&dir.join(LOG))?;
        if let Some(bytes) = opened.dropped_tail {
            tracing::warn!(session = %dir.display(), bytes, "dropped a torn capture record (an interrupted write)");
        }
        Ok(Session {
            dir: dir.to_owned(),
            manifest,
            captures: opened.records,
            dropped_tail: opened.dropped_tail,
            log: Some(log),
        })
    }

    /// Opens a session to read while another process may be capturing into it (the web page,
    /// `relight` beside `serve`): nothing is written, a torn tail is skipped but left on disk,
    /// and [`Session::add_capture`] refuses.
    pub fn open_read_only(dir: &Path) -> Result<Self, SessionError> {
        let manifest = read_manifest(dir)?;
        let opened = log::CaptureLog::read::<CaptureRecord>(&dir.join(LOG))?;
        Ok(Session {
            dir: dir.to_owned(),
            manifest,
            captures: opened.records,
            dropped_tail: opened.dropped_tail,
            log: None,
        })
    }

    /// Stores a capture: frame, probe, then the log record. Returns once it is durable.
    pub fn add_capture(
        &mut self,
        frame: &LinearImage,
        probe: &[f32],
        meta: CaptureMeta,
    ) -> Result<&CaptureRecord, SessionError> {
        self.add_frame(packed_frame::Source::Rgb(frame), probe, meta)
    }

    /// Stores a capture in the form the camera gave it (a raw camera's mosaic is what is kept).
    /// Returns once it is durable.
    pub fn add_frame(
        &mut self,
        frame: packed_frame::Source<'_>,
        probe: &[f32],
        meta: CaptureMeta,
    ) -> Result<&CaptureRecord, SessionError> {
        let seq = self.captures.last().map_or(1, |r| r.seq + 1);
        let want = (self.manifest.width, self.manifest.height);
        let (got_w, got_h) = frame.size();
        if (got_w, got_h) != want {
            return Err(SessionError::FrameSize { seq, got_w, got_h, want_w: want.0, want_h: want.1 });
        }
        assert_eq!(probe.len(), PROBE_LEN);
        let encoded = ProbeVector::encode(probe).map_err(|source| SessionError::Probe { seq, source })?;
        let packed = self.manifest.format_version >= 2;
        let frame_name = format!("frames/{seq:06}.{}", if packed { "plf" } else { "ppm" });
        let probe_name = format!("probes/{seq:06}.ppm");
        let frame_path = self.dir.join(&frame_name);
        let frame_crcs = if packed {
            let rects = packed_frame::stored_rects(want.0, want.1, self.manifest.stored_regions().as_deref());
            let mut crc = 0;
            atomic::write_with(&frame_path, |w| {
                crc = packed_frame::write(w, &frame, &rects)?;
                Ok(())
            })
            .map_err(|e| SessionError::io(&frame_path, e))?;
            self.write_lattice(seq, &frame, &rects, (&frame_path, crc))?;
            vec![crc]
        } else {
            match frame {
                packed_frame::Source::Rgb(img) => write_image(&frame_path, img)?,
                packed_frame::Source::Bayer(raw) => write_image(&frame_path, &raw.demosaic())?,
            }
        };
        let probe_img =
            LinearImage { width: PROBE_RES as u32, height: PROBE_RES as u32, data: encoded.vector.decode() };
        let probe_crcs = write_image(&self.dir.join(&probe_name), &probe_img)?;
        let record = CaptureRecord {
            seq,
            frame: frame_name,
            frame_crcs,
            probe: probe_name,
            probe_crcs,
            probe_clamped: encoded.clamped as u32,
            meta,
        };
        let lpath = self.dir.join(LOG);
        let log = self.log.as_mut().ok_or_else(|| SessionError::ReadOnly { path: self.dir.clone() })?;
        log.append(&record).map_err(|e| match e {
            log::LogError::Io { source, .. } => SessionError::io(&lpath, source),
            other => SessionError::Log(other),
        })?;
        self.captures.push(record);
        Ok(self.captures.last().expect("just pushed"))
    }

    /// Writes capture `seq`'s lattice file ([`lattice`]) of its frame as stored at `path`
    /// (`rects` kept): a raw mosaic's from the codes in memory, which the frame holds exactly,
    /// an RGB frame's read back from the file (its values are the stored codes').
    fn write_lattice(
        &self,
        seq: u32,
        source: &packed_frame::Source<'_>,
        rects: &[crate::base::Rect],
        (path, frame_crc): (&Path, u32),
    ) -> Result<(), SessionError> {
        let region = self.manifest.region();
        let key = lattice::Key { stride: lattice::stride_for(region, lattice::LATTICE_PIXELS), region, frame_crc };
        let bytes = match source {
            packed_frame::Source::Bayer(raw) => lattice::bytes(key, |y, row, bits| {
                let want = crate::base::Rect { x: region.x, y, w: region.w, h: 1 };
                packed_frame::read_rows_of_mosaic(raw, rects, want, row, bits).ok_or(FrameError::NotStored {
                    path: path.to_owned(),
                    rect: want,
                    stored: rects.to_vec(),
                })
            })?,
            packed_frame::Source::Rgb(_) => {
                let mut reader = FrameReader::open(path, vec![frame_crc])?;
                lattice::bytes(key, |y, row, bits| reader.read_rows_clipped(y, y + 1, region.x, region.w, row, bits))?
            }
        };
        let path = lattice::path(&self.dir, seq);
        let sub = self.dir.join(lattice::DIR);
        if !sub.is_dir() {
            // A session an older build made.
            std::fs::create_dir_all(&sub).map_err(|e| SessionError::io(&sub, e))?;
            atomic::sync_dir(&self.dir).map_err(|e| SessionError::io(&self.dir, e))?;
        }
        atomic::write_bytes(&path, &bytes).map_err(|e| SessionError::io(&path, e))
    }

    /// Opens capture i's frame for band reads, checking its size and checksums.
    pub fn frame_reader(&self, i: usize) -> Result<FrameReader, SessionError> {
        let rec = &self.captures[i];
        let r = FrameReader::open(&self.dir.join(&rec.frame), rec.frame_crcs.clone())?;
        r.expect_size(self.manifest.width, self.manifest.height)?;
        Ok(r)
    }

    /// Capture i's probe vector (the 64 × 64 × 3 grid, decoded from Q16).
    pub fn probe(&self, i: usize) -> Result<Vec<f32>, SessionError> {
        let rec = &self.captures[i];
        let mut r = FrameReader::open(&self.dir.join(&rec.probe), rec.probe_crcs.clone())?;
        r.expect_size(PROBE_RES as u32, PROBE_RES as u32)?;
        Ok(r.read_all()?.data)
    }

    /// Records that captures from now on come from a camera without an exposure lock
    /// (rewrites the manifest once).
    pub fn mark_exposure_unlocked(&mut self) -> Result<(), SessionError> {
        if self.manifest.exposure_unlocked {
            return Ok(());
        }
        self.manifest.exposure_unlocked = true;
        self.save_manifest()
    }

    /// Rewrites the manifest (atomically).
    pub fn save_manifest(&self) -> Result<(), SessionError> {
        write_manifest(&self.dir, &self.manifest)
    }

    /// Fails unless the session has enough captures to train.
    pub fn require_captures(&self, min: usize) -> Result<(), SessionError> {
        if self.captures.len() < min {
            return Err(SessionError::TooFewCaptures { path: self.dir.clone(), got: self.captures.len(), min });
        }
        Ok(())
    }
}

/// Whether `dir` holds nothing, or only the empty `frames/`, `probes/` (and `lattice/`) of a creation that
/// never got its manifest (made by an older build before it was killed).
fn unfinished_creation(dir: &Path) -> Result<bool, SessionError> {
    let io = |e| SessionError::io(dir, e);
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let name = entry.file_name();
        if name != "frames" && name != "probes" && name != lattice::DIR {
            return Ok(false);
        }
        let p = entry.path();
        if !p.is_dir() || std::fs::read_dir(&p).map_err(|e| SessionError::io(&p, e))?.next().is_some() {
            return Ok(false);
        }
    }
    Ok(true)
}

fn write_image(path: &Path, img: &LinearImage) -> Result<Vec<u32>, SessionError> {
    let mut crcs = Vec::new();
    atomic::write_with(path, |w| {
        crcs = frame::write_ppm16(w, img)?;
        Ok(())
    })
    .map_err(|e| SessionError::io(path, e))?;
    Ok(crcs)
}

#[cfg(test)]
pub(crate) mod tests;
