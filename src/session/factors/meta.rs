//! `meta.json`: what a training wrote and how its files are laid out.

use super::{B_LAYOUT, DIR, LEGACY_B_LAYOUT, META, MOSAIC_B_LAYOUT};
use crate::base::Rect;
use crate::sensor::profile::Cfa;
use crate::session::atomic;
use crate::session::{BadFile, SessionError};
use crate::solver::factors::plane::Cell;
use crate::solver::factors::{FactorBasis, CHANNELS};
use crate::solver::ChannelPrior;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FactorMeta {
    /// Captures the factors were trained on.
    pub n: usize,
    /// Common rank of `B`.
    pub k: usize,
    pub ranks: Vec<usize>,
    /// Probe length per channel (masked pixels).
    pub m: usize,
    /// The relit region of the frame.
    pub region: Rect,
    pub prior_crc: u32,
    pub b_crc: u32,
    pub mean_crc: u32,
    /// σ_1 per channel, for reports.
    pub sigma1: Vec<f64>,
    /// Share of probe variance the kept components hold, per channel.
    pub energy: Vec<f64>,
    /// How `b.i16` is laid out ([`B_LAYOUT`]); factors of another layout must be retrained.
    #[serde(default)]
    pub b_layout: String,
    /// λ's η (relative to σ_1²) for probe photos under `--eta session`: chosen by `train`
    /// (two-fold; leave-one-out below 24 captures or when a half's probes do not vary), or given
    /// to `eval --eta VALUE`.
    #[serde(default)]
    pub session_eta: Option<f64>,
    /// The η closed-form leave-one-out chose with the rank, when `session_eta` is the two-fold
    /// choice (recorded for `eval`; absent in sessions trained before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loo_eta: Option<f64>,
    /// The two-fold criterion's curve ([`crate::solver::twofold`]): mean PSNR of the held-out
    /// captures per η. Empty when leave-one-out chose `session_eta`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub eta_curve: Vec<crate::solver::twofold::FoldPoint>,
    /// Where the captures clipped (`clip.bin`, [`crate::session::clip_map`]); factors trained before it
    /// have none and relight every pixel through the factors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<crate::session::clip_map::ClipMeta>,
    /// Leave-one-out error and best η per rank tried when training chose the rank
    /// ([`crate::solver::loo::choose_rank_eta`]); empty when the rank was given.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rank_curve: Vec<crate::solver::loo::RankPoint>,
    /// η (relative to σ₁²) at which the clip-aware pass predicts clipped values, chosen by
    /// [`crate::pipeline::clip_eta::choose`]; factors trained before it predict at λ's η.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip_eta: Option<f64>,
    /// The criterion's curve that choice was made on.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clip_curve: Vec<crate::solver::censored::ShortfallPoint>,
    /// Factors kept in the sensor's mosaic (a raw session's); absent: three channels a pixel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mosaic: Option<MosaicFactors>,
}

/// What relighting needs to know of factors kept in a raw sensor's mosaic: where its samples
/// are and how they become RGB. The relit mosaic is demosaiced as the camera's frames are
/// ([`crate::sensor::mosaic::demosaic_values`]; the white balance is already in the samples),
/// then the colour matrix applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MosaicFactors {
    /// The samples `B` and `Ī` cover, in frame coordinates: the relit region and the sample
    /// beyond each side its demosaic reads, where the frames store one.
    pub plane: Rect,
    /// The colour filter pattern at the frame's corner.
    pub cfa: Cfa,
    /// Camera RGB to linear sRGB, diagonal (a matrix that mixes channels keeps RGB factors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour_matrix: Option<[[f64; 3]; 3]>,
    /// The range `(lo, hi)` of the samples per channel, which sets `B`'s i16 scales
    /// ([`FactorBasis::with_range`]).
    pub range: [(f64, f64); CHANNELS],
}

impl MosaicFactors {
    /// The colours of the plane's first two rows and columns.
    pub fn cell(&self) -> Cell {
        let at = |dx: u32, dy: u32| self.cfa.colour_at(self.plane.x + dx, self.plane.y + dy);
        [[at(0, 0), at(1, 0)], [at(0, 1), at(1, 1)]]
    }
}

impl FactorMeta {
    /// The basis the factors were stored with: `priors`' components at the scales of the values
    /// they hold (relative to white for RGB, the mosaic's sample range for a mosaic).
    pub fn basis(&self, priors: &[ChannelPrior]) -> FactorBasis {
        match &self.mosaic {
            Some(m) => FactorBasis::with_range(priors, m.range),
            None => FactorBasis::new(priors),
        }
    }

    /// The η rendered probes (`--light`, `--envmap`) take under `--eta session`, relative to
    /// σ₁²: leave-one-out's. The two-fold η is measured on probe photos; on still-life it cost the
    /// rendered lights and maps 0.15 dB (22.75 against 22.90 over 15), so they keep the η their
    /// route was measured at (docs/history.md). Sessions trained before the two-fold choice
    /// have only `session_eta`, which was leave-one-out's.
    pub fn rendered_eta(&self) -> Option<f64> {
        self.loo_eta.or(self.session_eta)
    }
}

pub fn meta_path(session: &Path) -> PathBuf {
    session.join(DIR).join(META)
}

pub fn load_meta(session: &Path) -> Result<FactorMeta, SessionError> {
    let path = meta_path(session);
    if !path.exists() {
        return Err(SessionError::NotTrained { path: session.to_owned() });
    }
    let bytes = std::fs::read(&path).map_err(|e| SessionError::io(&path, e))?;
    let meta: FactorMeta =
        serde_json::from_slice(&bytes).map_err(|e| SessionError::BadManifest { path: path.clone(), why: e.into() })?;
    let mosaic_ok = meta.b_layout == MOSAIC_B_LAYOUT && meta.mosaic.is_some();
    if meta.b_layout != B_LAYOUT && meta.b_layout != LEGACY_B_LAYOUT && !mosaic_ok {
        return Err(SessionError::BadManifest {
            path,
            why: BadFile::Layout { found: meta.b_layout.clone(), reads: B_LAYOUT },
        });
    }
    Ok(meta)
}

pub fn save_meta(dir: &Path, meta: &FactorMeta) -> Result<(), SessionError> {
    let path = dir.join(META);
    let bytes = serde_json::to_vec_pretty(meta).expect("meta serialises");
    atomic::write_bytes(&path, &bytes).map_err(|e| SessionError::io(&path, e))
}
