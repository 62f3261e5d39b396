//! Argument definitions: the names and flags README.md lists, each one checked against it by tests/readme.rs.

use clap::{Args, Parser, Subcommand};
use probelight::base::{Rect, Transfer};
use probelight::probe::calibrate::BallPreset;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "probelight", version, about = "Bayesian Relighting appliance: capture, train, relight")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// The command line, with what clap's rules cannot state refused as a usage error (exit 2):
    /// an option that means something only beside another.
    pub fn parse_checked() -> Cli {
        let cli = Cli::parse();
        if let Err(e) = cli.command.check() {
            e.exit();
        }
        cli
    }
}

impl Command {
    fn check(&self) -> Result<(), clap::Error> {
        use clap::CommandFactory;
        match self {
            // `requires = "envmap"` on --yaw did not refuse this (clap 4.6): checked by hand.
            Command::Relight(RelightArgs { yaw: Some(_), envmap: None, .. }) => Err(Cli::command().error(
                clap::error::ErrorKind::MissingRequiredArgument,
                "--yaw turns an environment map: give --envmap HDR with it, or leave --yaw out",
            )),
            Command::Relight(RelightArgs { exposures: Some(_), probe_photo, .. }) if probe_photo.is_empty() => {
                Err(Cli::command().error(
                    clap::error::ErrorKind::MissingRequiredArgument,
                    "--exposures gives the times of bracketed probe photos: give --probe-photo A,B,… with it, or leave --exposures out",
                ))
            }
            _ => Ok(()),
        }
    }
}

#[derive(Subcommand)]
pub enum Command {
    /// The embedded default: synthetic capture, import, train, relight, figures.
    Demo(DemoArgs),
    /// Render a synthetic capture (frames, metadata, ground truth).
    Synth(SynthArgs),
    /// Import a folder of photographs as a session.
    Import(ImportArgs),
    /// Calibrate the probe (ball outline, material, per-capture lights), learn the probe prior
    /// and the low-rank target factors, and choose the session's η by leave-one-out.
    Train(TrainArgs),
    /// Re-run the probe calibration of a session (train does it too).
    Calibrate {
        session: PathBuf,
        #[arg(long, default_value = "auto")]
        ball: BallPreset,
        #[arg(long, default_value_t = probelight::probe::calibrate::DIRECTIONS)]
        directions: usize,
    },
    /// Export what the calibration learnt (`--lp`), or a virtual dome for RTI tools (`--dome`).
    Export(ExportArgs),
    /// A page to look at a session and relight it by dragging the light (read-only).
    View {
        session: PathBuf,
        /// Where to listen, ADDR:PORT (an interface name such as usb0 works as ADDR).
        #[arg(long, default_value = "127.0.0.1:8080")]
        listen: Vec<String>,
    },
    /// Relight the target for a novel probe.
    Relight(RelightArgs),
    /// Speed and memory figures on this machine (never asserted, only reported).
    Bench {
        /// Also measure training and relighting a large session stored in DIR (peak memory).
        #[arg(long)]
        store: Option<PathBuf>,
        /// Measure only what one capture costs (bytes on disk, CPU, write and fsync, the rate a
        /// card allows), on the storage of --store DIR (default: the system's temp folder).
        #[arg(long)]
        capture: bool,
        /// Measure only the clip-aware pass (relighting pixels that clipped in some captures),
        /// scratch files in --store DIR (default: the system's temp folder).
        #[arg(long)]
        clip: bool,
        /// With --store: the session's frames are raw 12-bit sensor mosaics (what a raw camera
        /// stores), not smooth RGB.
        #[arg(long)]
        raw: bool,
        #[arg(long, default_value_t = 272)]
        captures: usize,
        #[arg(long, default_value_t = 2592)]
        width: u32,
        #[arg(long, default_value_t = 1944)]
        height: u32,
    },
    #[command(hide = true)]
    BenchPhase {
        phase: String,
        /// Store raw 12-bit sensor frames (the capture bench's) instead of smooth RGB ones.
        #[arg(long)]
        raw: bool,
        #[arg(long)]
        dir: PathBuf,
        #[arg(long)]
        captures: usize,
        #[arg(long)]
        width: u32,
        #[arg(long)]
        height: u32,
    },
    /// Capture a sweep with the board's camera (or --camera) into a session.
    Sweep(SweepArgs),
    /// What a board file sets up: the profile it chose (for `board = "auto"`, from the
    /// Raspberry Pi's model), its camera, button, light, console and page, and the device nodes
    /// they open (which the service unit must allow).
    Board {
        #[arg(long, default_value = "/etc/probelight/board.toml")]
        board: PathBuf,
    },
    /// The appliance: button, console, indicator, camera and store, until SIGTERM.
    Serve {
        #[arg(long)]
        board: PathBuf,
        /// Overrides the board's console: `stdin` or a serial device such as /dev/ttyGS0.
        #[arg(long)]
        console: Option<String>,
        /// Overrides the board's sessions folder.
        #[arg(long)]
        sessions: Option<PathBuf>,
        /// Overrides the board's camera: replay:DIR, replay-loop:DIR, v4l:/dev/videoN, libcamera[:ID].
        #[arg(long)]
        camera: Option<String>,
        /// Overrides the board's web page addresses, ADDR:PORT (repeat for several; an interface
        /// name such as usb0 works as ADDR; `none` for no page).
        #[arg(long)]
        listen: Vec<String>,
    },
    /// Leave-one-out table over the captures (and fidelity against ground truth, if known).
    Eval(EvalArgs),
}

/// A `--light` that is not `X,Y,Z[:SPREAD]`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LightArgError {
    #[error("bad spread in `{0}`: degrees 0 to 90")]
    Spread(String),
    #[error("bad light `{0}`: expected X,Y,Z[:SPREAD]")]
    Syntax(String),
    #[error("bad light `{0}`: expected X,Y,Z[:SPREAD], a non-zero direction and 0 ≤ SPREAD ≤ 90 degrees")]
    Range(String),
}

/// Parses `X,Y,Z[:SPREAD]` (spread in degrees, 0 to 90).
pub fn parse_light(s: &str) -> Result<([f64; 3], f64), LightArgError> {
    let (dir, spread) = match s.split_once(':') {
        Some((d, e)) => (d, e.trim().parse::<f64>().map_err(|_| LightArgError::Spread(s.to_owned()))?),
        None => (s, 0.0),
    };
    let v: Vec<f64> = dir
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| LightArgError::Syntax(s.to_owned()))?;
    match v[..] {
        [x, y, z]
            if v.iter().all(|c| c.is_finite()) && (0.0..=90.0).contains(&spread) && v.iter().any(|c| *c != 0.0) =>
        {
            Ok(([x, y, z], spread))
        }
        _ => Err(LightArgError::Range(s.to_owned())),
    }
}

// The arguments of `probelight demo` (its about text is the variant's doc).
#[derive(Args)]
pub struct DemoArgs {
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    /// Number of captures in the synthetic sweep.
    #[arg(long, default_value_t = 120)]
    pub captures: usize,
}

// The arguments of `probelight synth` (its about text is the variant's doc).
#[derive(Args)]
pub struct SynthArgs {
    /// The scene: still-life, cutlery or texture.
    #[arg(long, default_value = "still-life")]
    pub scene: String,
    #[arg(long, default_value_t = 120)]
    pub captures: usize,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = 400)]
    pub width: u32,
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Write raw RGGB mosaics (16-bit PGM of sensor codes) instead of RGB frames.
    #[arg(long)]
    pub bayer: bool,
    /// The probe ball: snooker, gray or chrome.
    #[arg(long, default_value = "snooker")]
    pub ball: BallPreset,
    /// How the captures are lit: `sweep` (a spotlight over the walls) or `dome` (known point
    /// lights, as an RTI dome); the true directions go to `lights.lp`.
    #[arg(long, default_value = "sweep")]
    pub rig: probelight::synth::rig::LightRig,
    /// Truth lights beyond the eight built-in ones: random wall patches (6° to 40°, tinted)
    /// and distant lights (0° to 25°), alternately, for fidelity measurements that do not
    /// hang on a few lights. The captures and the built-in lights do not change with it.
    #[arg(long, default_value_t = 0)]
    pub extra_truth: usize,
}

// The arguments of `probelight import` (its about text is the variant's doc).
#[derive(Args)]
pub struct ImportArgs {
    /// The folder of frames (PNG, TIFF, JPEG, EXR, HDR, PPM, TGA; sorted by name).
    pub dir: PathBuf,
    /// Where the ball is in every frame (or, with --probe-dir, in every probe picture):
    /// X,Y,SIZE in pixels, a square a little larger than the ball, or `auto` to find it in
    /// the first frames (default for a `probelight synth` recording: the box in its
    /// scene.json; with --probe-dir: found in the pictures).
    #[arg(long)]
    pub probe_box: Option<String>,
    /// Probe shot in separate pictures, matched to the frames by sorted name.
    #[arg(long)]
    pub probe_dir: Option<PathBuf>,
    /// The session directory to create (it must not exist).
    #[arg(long)]
    pub session: PathBuf,
    /// The region to relight, X,Y,W,H in pixels (default: the whole frame, or the recording's).
    #[arg(long)]
    pub target_box: Option<Rect>,
    /// How pixel values map to light: auto (8-bit files are sRGB, deeper ones linear), linear, srgb.
    #[arg(long, default_value = "auto")]
    pub transfer: Transfer,
    /// The code at which the sensor clips, in the files' units; samples at or above it are
    /// relit as clipped. Default: where a 10-, 12- or 14-bit sensor shifted into 16-bit files
    /// clips (65472, 65520, 65532) when many frames pile up there, else the format's largest
    /// (65535 or 255). A 12-bit sensor written unshifted clips at 4095.
    #[arg(long)]
    pub white: Option<u32>,
}

// The arguments of `probelight train` (its about text is the variant's doc).
#[derive(Args)]
pub struct TrainArgs {
    pub session: PathBuf,
    /// Principal components kept per channel: `auto` chooses them with η by leave-one-out
    /// over the captures (up to what 1 GiB of factors holds, at least 64), or a number
    /// (at most the captures less one).
    #[arg(long, default_value = "auto")]
    pub rank: probelight::pipeline::train::Rank,
    /// The ball the calibration starts from and prefers: snooker, gray, chrome or auto.
    #[arg(long, default_value = "auto")]
    pub ball: BallPreset,
    /// Directions of the calibration's light model (more resolve sharper highlights; the
    /// cost grows with their square).
    #[arg(long, default_value_t = probelight::probe::calibrate::DIRECTIONS)]
    pub directions: usize,
    /// Keep a raw session's factors as three channels a pixel (its frames demosaiced first),
    /// not in the sensor's mosaic at a third of the bytes; for comparing the two.
    #[arg(long)]
    pub rgb_factors: bool,
}

// The arguments of `probelight export` (its about text is the variant's doc).
#[derive(Args)]
pub struct ExportArgs {
    pub session: PathBuf,
    /// A RelightLab / RTIBuilder light-position file (N, then `filename x y z` per capture),
    /// with every capture written beside it as an image those tools open (`NAME_0001.jpg`
    /// for `NAME.lp`); its folder is made if missing and nothing in it is overwritten.
    #[arg(long, required_unless_present = "dome")]
    pub lp: Option<PathBuf>,
    /// The captures' format with --lp: jpg (8-bit sRGB), png or tif (16-bit linear).
    #[arg(long, default_value = "jpg", requires = "lp")]
    pub images: probelight::pipeline::rti::ImageFormat,
    /// Relight the target under N distant lights spread over the hemisphere facing the
    /// camera and write the images plus `dome.lp` into --out (for RelightLab / RTIBuilder
    /// to fit PTM, HSH or RBF).
    #[arg(long, requires = "out", value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub dome: Option<u32>,
    /// The dome's folder (created; must be empty if it exists).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

// The arguments of `probelight relight` (its about text is the variant's doc).
#[derive(Args)]
pub struct RelightArgs {
    pub session: PathBuf,
    /// A photo of the scene with the ball, from the session's camera; several, comma-separated,
    /// are one probe at several exposures (a bracket), merged into one in the first photo's
    /// units, the shorter ones filling in its clipped highlight.
    #[arg(long, group = "source", value_delimiter = ',', num_args = 1..)]
    pub probe_photo: Vec<PathBuf>,
    /// The bracket's exposure times in seconds, one per --probe-photo (1/250 or 0.004); read
    /// from the photos' EXIF when left out.
    #[arg(long, value_delimiter = ',', num_args = 1.., value_parser = probelight::pipeline::relight::parse_exposure)]
    pub exposures: Option<Vec<f64>>,
    #[arg(long, group = "source")]
    pub probe_image: Option<PathBuf>,
    /// X,Y,Z[:SPREAD]: a distant light towards X,Y,Z in camera space (+X right, +Y up, +Z
    /// towards the camera), SPREAD its angular radius in degrees (default 0: small).
    #[arg(long, group = "source", allow_hyphen_values = true)]
    pub light: Option<String>,
    #[arg(long, group = "source")]
    pub envmap: Option<PathBuf>,
    /// Turn the environment map about +Y, in degrees (only with --envmap; default 0).
    #[arg(long, allow_hyphen_values = true)]
    pub yaw: Option<f64>,
    /// η relative to σ₁², `session` (chosen at train time: by two-fold cross-validation along
    /// this route for photos, by leave-one-out for --light and --envmap; or given to
    /// `probelight eval --eta`), or `gcv` (generalised cross-validation per probe photo; for
    /// --light and --envmap the discrepancy principle), below the session's on every scene
    /// measured.
    #[arg(long, default_value = "session")]
    pub eta: probelight::pipeline::relight::EtaChoice,
    /// Run the negative-pixel second pass with η₂ = FACTOR · η (a finite factor > 0).
    #[arg(long, allow_hyphen_values = true)]
    pub second_pass: Option<f64>,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub coefficients: Option<PathBuf>,
    /// How pixels that clipped in some captures are relit: `censored` (the captures that
    /// clipped there are predicted from the others, at least white), `restricted` (λ solved
    /// without them) or `off`.
    #[arg(long, default_value = "censored")]
    pub clip_aware: probelight::pipeline::relight::ClipMode,
    /// Same as `--clip-aware off`: every pixel through the factors, clipped values as they are.
    #[arg(long, conflicts_with = "clip_aware")]
    pub no_clip_aware: bool,
    /// η (relative to σ₁²) at which the clip-aware pass predicts the clipped values from the
    /// other captures: `session` (the one training chose by least shortfall below the clipped
    /// values), `same` (λ's η) or a number.
    #[arg(long, default_value = "session")]
    pub clip_eta: probelight::pipeline::relight::ClipEta,
    /// Whether a probe photo keeps the paper's Σλ = 1: `auto` fits Σλ (the probe's power
    /// relative to the captures') and keeps the fit when it lies more than 25 % from 1, as
    /// for a photo taken in another room or at another exposure; `one` always keeps Σλ = 1,
    /// `free` always fits it. Rendered probes (--light, --envmap) always keep Σλ = 1.
    #[arg(long, default_value = "auto")]
    pub sum: probelight::pipeline::relight::sum_rule::SumChoice,
}

// The arguments of `probelight sweep` (its about text is the variant's doc).
#[derive(Args)]
pub struct SweepArgs {
    #[arg(long)]
    pub board: PathBuf,
    #[arg(long)]
    pub session: PathBuf,
    /// Overrides the board's camera: replay:DIR, v4l:/dev/videoN, libcamera[:ID].
    #[arg(long)]
    pub camera: Option<String>,
    /// Where the ball is in the frame: X,Y,SIZE, or `auto` to find it in the first frames
    /// (default: the session's, or a replayed recording's scene.json).
    #[arg(long)]
    pub probe_box: Option<String>,
    #[arg(long)]
    pub target_box: Option<Rect>,
    /// Captures in the sweep (default: the board's).
    #[arg(long)]
    pub captures: Option<usize>,
    /// Pace continuous captures by the wall clock even when replaying.
    #[arg(long)]
    pub realtime: bool,
    /// Capture with a camera that has no exposure control (the session is recorded as
    /// unlocked); the board's `allow_unlocked_exposure` does the same.
    #[arg(long)]
    pub allow_unlocked_exposure: bool,
}

// The arguments of `probelight eval` (its about text is the variant's doc).
#[derive(Args)]
pub struct EvalArgs {
    pub session: PathBuf,
    /// η of the leave-one-out rows: `loo` (the one leave-one-out chooses) or a number
    /// relative to σ₁², which is also recorded as the session's η for `relight --eta session`.
    #[arg(long, default_value = "loo")]
    pub eta: probelight::pipeline::eval::LooEta,
    /// An RTI light file (`N`, then `filename x y z` per capture) with the captures' known
    /// directions: hold each capture out and compare its probe photo, `--light` at its
    /// direction, a PTM fit and the nearest light (instead of the usual table).
    #[arg(long)]
    pub lp: Option<PathBuf>,
}
