//! The lattice files against the frames they were read from.

use super::*;
use crate::base::LinearImage;
use crate::pipeline::frames::{self, Bands, Pass};
use crate::rng::Rng;
use crate::sensor::profile::{Cfa, SensorProfile};
use crate::sensor::RawMosaic;
use crate::session::manifest::Manifest;
use crate::session::packed_frame::Source;
use crate::session::{CaptureMeta, Session, SessionError};

const N: usize = 5;
/// 79163 pixels: the default lattice takes every second row and column.
const W: u32 = 301;
const H: u32 = 263;

/// Every capture's values and clip bits as a lattice pass hands them over, in its order.
#[derive(Default, PartialEq, Debug)]
struct Collect {
    seen: Vec<(usize, Vec<u32>, Vec<u8>)>,
}

impl Pass for Collect {
    type Error = SessionError;
    fn capture(&mut self, i: usize, rgb: &[f32], clipped: &[u8]) -> Result<(), SessionError> {
        // The values' bits, so that equality is bit for bit.
        self.seen.push((i, rgb.iter().map(|v| v.to_bits()).collect(), clipped.to_vec()));
        Ok(())
    }
}

fn collect(s: &Session, stride: u32) -> Collect {
    let mut pass = Collect::default();
    frames::run(s, N, Bands::Lattice { stride, rows: 7 }, &mut pass).unwrap();
    pass
}

fn session(dir: &std::path::Path, raw: bool, target: Option<Rect>) -> Session {
    let manifest = Manifest::for_camera(W, H, Rect { x: 0, y: 0, w: 40, h: 40 }, target, "t".into());
    let mut s = Session::create(dir, manifest).unwrap();
    let mut rng = Rng::new(7);
    for i in 0..N {
        let grid = vec![0.1f32 + i as f32 * 0.01; crate::base::PROBE_LEN];
        if raw {
            let profile = SensorProfile {
                name: "t".into(),
                bits: 10,
                black_level: 64.0,
                white_level: 1000.0,
                cfa: Cfa::Grbg,
                colour_matrix: None,
            };
            // Noise about a slope, some codes at white (clipped) and below black.
            let codes =
                (0..W * H).map(|p| (f64::from(p % W) * 3.0 + 900.0 * rng.uniform()).min(1023.0) as u16).collect();
            let mosaic = RawMosaic { width: W, height: H, codes, profile, gains: [1.4 + 0.1 * i as f64, 1.1] };
            s.add_frame(Source::Bayer(&mosaic), &grid, CaptureMeta::default()).unwrap();
        } else {
            let mut img = LinearImage::new(W, H);
            img.data.iter_mut().for_each(|v| *v = (rng.uniform() * 1.1) as f32);
            s.add_capture(&img, &grid, CaptureMeta::default()).unwrap();
        }
    }
    s
}

fn default_stride(s: &Session) -> u32 {
    stride_for(s.manifest.region(), LATTICE_PIXELS)
}

#[test]
fn a_pass_reads_the_lattice_files_as_it_would_the_frames_bit_for_bit() {
    for (raw, target) in [(true, None), (false, None), (true, Some(Rect { x: 3, y: 5, w: 290, h: 250 }))] {
        let dir = tempfile::tempdir().unwrap();
        let s = session(&dir.path().join("s"), raw, target);
        let stride = default_stride(&s);
        assert!(stride >= 2 || target.is_some());
        for rec in &s.captures {
            assert!(path(&s.dir, rec.seq).is_file(), "capture {} has its lattice file", rec.seq);
        }
        let from_files = collect(&s, stride);
        assert!(from_files.seen.iter().any(|(_, _, bits)| bits.iter().any(|&b| b != 0)) || !raw, "some clip bits");
        // The pass reads the files: a value rewritten in one (its row's checksum with it) shows.
        let p = path(&s.dir, s.captures[0].seq);
        let mut bytes = std::fs::read(&p).unwrap();
        let cols = lattice(s.manifest.region(), stride).1.len();
        let body = HEADER_LEN as usize..HEADER_LEN as usize + cols * 13;
        bytes[body.start..body.start + 4].copy_from_slice(&12345.0f32.to_le_bytes());
        let crc = crc32fast::hash(&bytes[body.clone()]);
        bytes[body.end..body.end + 4].copy_from_slice(&crc.to_le_bytes());
        std::fs::write(&p, &bytes).unwrap();
        let changed = collect(&s, stride);
        assert_eq!(changed.seen[0].1[0], 12345.0f32.to_bits());
        assert_eq!(changed.seen[1..], from_files.seen[1..]);
        std::fs::remove_dir_all(s.dir.join(DIR)).unwrap();
        assert_eq!(from_files, collect(&s, stride), "raw {raw}, target {target:?}");
    }
}

#[test]
fn a_damaged_stale_or_short_lattice_file_leaves_the_pass_to_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let s = session(&dir.path().join("s"), true, None);
    let stride = default_stride(&s);
    // The same captures without lattice files.
    let copy = {
        let copy = dir.path().join("copy");
        std::fs::create_dir(&copy).unwrap();
        for sub in ["frames", "probes"] {
            let from = s.dir.join(sub);
            std::fs::create_dir(copy.join(sub)).unwrap();
            for e in std::fs::read_dir(&from).unwrap() {
                let e = e.unwrap();
                std::fs::copy(e.path(), copy.join(sub).join(e.file_name())).unwrap();
            }
        }
        for f in ["manifest.json", "captures.log"] {
            std::fs::copy(s.dir.join(f), copy.join(f)).unwrap();
        }
        Session::open_read_only(&copy).unwrap()
    };
    let frames_only = collect(&copy, stride);
    let seq = |i: usize| s.captures[i].seq;
    // A byte of a row's values flipped: that row fails its checksum.
    let p = path(&s.dir, seq(1));
    let mut bytes = std::fs::read(&p).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x10;
    std::fs::write(&p, &bytes).unwrap();
    // Another capture's file: made for another frame.
    std::fs::copy(path(&s.dir, seq(0)), path(&s.dir, seq(2))).unwrap();
    // Cut short.
    let p = path(&s.dir, seq(3));
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 5]).unwrap();
    assert_eq!(collect(&s, stride), frames_only);
    let key = |i: usize| Key { stride, region: s.manifest.region(), frame_crc: s.captures[i].frame_crcs[0] };
    assert!(LatticeFile::open(&path(&s.dir, seq(2)), key(2)).unwrap().is_none());
    assert!(LatticeFile::open(&path(&s.dir, seq(3)), key(3)).unwrap().is_none());
    assert!(LatticeFile::open(&path(&s.dir, seq(4)), key(4)).unwrap().is_some());
    // A lattice the files were not made for reads the frames.
    assert_eq!(collect(&s, stride + 1), collect(&copy, stride + 1));
}
