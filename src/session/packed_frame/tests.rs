//! Tests of [`super`]: round trips, crops, previews, damage.

use super::*;
use crate::base::transfer::{srgb8_table, srgb_encode};
use crate::rng::Rng;
use crate::sensor::mosaic::demosaic;
use crate::sensor::profile::Cfa;
use crate::session::frame::FrameError;
use std::path::PathBuf;

fn raw(w: u32, h: u32, seed: u64) -> RawMosaic {
    let mut rng = Rng::new(seed);
    let profile = SensorProfile {
        name: "test".into(),
        bits: 12,
        black_level: 256.0,
        white_level: 4095.0,
        cfa: Cfa::Grbg,
        colour_matrix: Some([[1.6, -0.4, -0.2], [-0.3, 1.5, -0.2], [0.0, -0.5, 1.5]]),
    };
    let codes = (0..w * h)
        .map(|i| {
            let (x, y) = (f64::from(i % w), f64::from(i / w));
            (300.0 + 3000.0 * (x / f64::from(w)) * (0.5 + 0.5 * (y / 7.0).sin()) + 40.0 * rng.uniform()) as u16
        })
        .collect();
    RawMosaic { width: w, height: h, codes, profile, gains: [1.9, 1.4] }
}

fn stored(source: &Source<'_>, keep: Option<&[Rect]>) -> (tempfile::TempDir, PathBuf, u32) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.plf");
    let (w, h) = source.size();
    let mut bytes = Vec::new();
    let crc = write(&mut bytes, source, &stored_rects(w, h, keep)).unwrap();
    std::fs::write(&path, bytes).unwrap();
    (dir, path, crc)
}

#[test]
fn a_raw_frame_reads_back_as_the_whole_frame_demosaiced_in_any_band_and_region() {
    let m = raw(61, 53, 1);
    let full = demosaic(&m.codes, m.width, m.height, &m.profile, m.gains);
    let target = Rect { x: 7, y: 9, w: 30, h: 33 };
    let ball = Rect { x: 40, y: 0, w: 21, h: 20 };
    for keep in [None, Some(&[target, ball][..])] {
        let (_d, path, crc) = stored(&Source::Bayer(&m), keep);
        assert!(is_packed(&path));
        let mut r = PackedReader::open(&path, Some(crc)).unwrap();
        let rect = if keep.is_some() { target } else { Rect { x: 0, y: 0, w: 61, h: 53 } };
        // Bands of odd heights that straddle the stored bands, as training reads them.
        let mut y = rect.y;
        for rows in [1u32, 5, 16, 17, 3, 100] {
            let y1 = (y + rows).min(rect.y + rect.h);
            if y >= y1 {
                break;
            }
            let mut out = vec![0.0; (y1 - y) as usize * rect.w as usize * 3];
            r.read_rows(y, y1, rect.x, rect.w, &mut out).unwrap();
            for (i, v) in out.iter().enumerate() {
                let (px, c) = (i / 3, i % 3);
                let (x, yy) = (rect.x + px as u32 % rect.w, y + px as u32 / rect.w);
                assert_eq!(*v, full.pixel(x, yy)[c], "pixel ({x}, {yy}) channel {c}");
            }
            y = y1;
        }
        let mut out = vec![0.0; 20 * 21 * 3];
        let got = r.read_rows(0, 20, 40, 21, &mut out);
        assert!(got.is_ok(), "the ball's region reads: {got:?}");
        assert_eq!(out[5 * 21 * 3 + 4 * 3 + 1], full.pixel(44, 5)[1]);
    }
}

#[test]
fn rgb_frames_round_trip_to_sixteen_bits_and_cropped_frames_refuse_what_they_do_not_hold() {
    let mut img = LinearImage::new(40, 37);
    let mut rng = Rng::new(4);
    img.data.iter_mut().for_each(|v| *v = rng.uniform() as f32);
    let target = Rect { x: 10, y: 10, w: 12, h: 12 };
    let (_d, path, crc) = stored(&Source::Rgb(&img), Some(&[target]));
    let mut r = PackedReader::open(&path, Some(crc)).unwrap();
    let mut out = vec![0.0; 12 * 12 * 3];
    r.read_rows(10, 22, 10, 12, &mut out).unwrap();
    for (i, v) in out.iter().enumerate() {
        let (px, c) = (i / 3, i % 3);
        let want = img.pixel(10 + px as u32 % 12, 10 + px as u32 / 12)[c];
        assert!((v - want).abs() <= 0.5 / 65535.0 + 1e-7);
    }
    let mut out = vec![0.0; 3 * 3 * 3];
    match r.read_rows(0, 3, 0, 3, &mut out) {
        Err(FrameError::NotStored { stored, .. }) => assert_eq!(stored, vec![Rect { x: 9, y: 9, w: 14, h: 14 }]),
        other => panic!("expected NotStored, got {other:?}"),
    }
    // The whole frame: the stored box as stored, elsewhere the preview: the average of four
    // 2 × 2 cells of each 8 × 8 block.
    let all = r.read_all().unwrap();
    assert_eq!(all.pixel(12, 12)[..], read_box(&mut r, 12, 12)[..]);
    let cell = |i: u32| (4 * (i / 4 % 2) + i % 2, 4 * (i / 8) + i / 2 % 2);
    for c in 0..3 {
        let avg = (0..16).map(|i| img.pixel(cell(i).0, cell(i).1)[c]).sum::<f32>() / 16.0;
        let (got, want) = (srgb_encode(all.pixel(0, 0)[c]), srgb_encode(avg));
        assert!((got - want).abs() <= 0.5 / 255.0 + 1e-5, "channel {c}: {got} vs {want}");
    }
    assert!(matches!(PackedReader::open(&path, Some(crc ^ 1)), Err(FrameError::Checksum { .. })));
}

fn read_box(r: &mut PackedReader, x: u32, y: u32) -> Vec<f32> {
    let mut px = vec![0.0; 3];
    r.read_rows(y, y + 1, x, 1, &mut px).unwrap();
    px
}

/// A raw frame stored as a target box and a ball keeps a preview of the rest: `read_all`
/// shows it outside the regions, near the whole demosaic's block averages; a damaged preview
/// fails `read_all` by name and leaves the regions readable.
#[test]
fn cropped_frames_keep_a_preview_of_the_whole_frame() {
    let m = raw(96, 70, 3);
    let full = demosaic(&m.codes, m.width, m.height, &m.profile, m.gains);
    let target = Rect { x: 30, y: 20, w: 20, h: 20 };
    let (_d, path, crc) = stored(&Source::Bayer(&m), Some(&[target]));
    let mut r = PackedReader::open(&path, Some(crc)).unwrap();
    let p = r.header.preview.expect("a cropped frame has a preview");
    assert_eq!(p.scale, 8);
    let all = r.read_all().unwrap();
    for (x, y) in [(0u32, 0u32), (10, 60), (80, 7), (95, 63)] {
        let (bx, by) = (x / 8 * 8, y / 8 * 8);
        // The four 2 × 2 cells at the block's corner, half-way across, down and both.
        let cell = |i: u32| (bx + 4 * (i / 4 % 2) + i % 2, by + 4 * (i / 8) + i / 2 % 2);
        for c in 0..3 {
            let avg = (0..16).map(|i| full.pixel(cell(i).0, cell(i).1)[c]).sum::<f32>() / 16.0;
            let (got, want) = (srgb_encode(all.pixel(x, y)[c]), srgb_encode(avg));
            assert!((got - want).abs() < 0.06, "({x}, {y}) channel {c}: {got} vs {want}");
        }
    }
    assert_eq!(all.pixel(35, 25)[..], read_box(&mut r, 35, 25)[..]);
    // The whole frame stored: no preview.
    let (_d2, whole, _) = stored(&Source::Bayer(&m), None);
    assert_eq!(PackedReader::open(&whole, None).unwrap().header.preview, None);

    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() - 3;
    bytes[at] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let mut r = PackedReader::open(&path, Some(crc)).unwrap();
    let e = r.read_all().unwrap_err().to_string();
    assert!(e.contains("preview"), "{e}");
    let mut out = vec![0.0; 20 * 20 * 3];
    r.read_rows(20, 40, 30, 20, &mut out).unwrap();
}

/// An 8-bit camera's frame (values decoded from 8-bit sRGB) is stored as its codes, reads
/// back value for value, and takes at most half the bytes of 16 bits; one value that is no
/// such code keeps the frame at 16 bits.
#[test]
fn eight_bit_srgb_frames_are_stored_as_their_codes() {
    let table = srgb8_table();
    let mut img = LinearImage::new(33, 21);
    let mut rng = Rng::new(8);
    img.data
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| *v = table[(i / 3 % 33 * 7 + (rng.uniform() * 9.0) as usize) % 256]);
    let header = |path: &Path| PackedReader::open(path, None).unwrap().header;
    let (_d, path, crc) = stored(&Source::Rgb(&img), None);
    assert_eq!(header(&path).layout, Layout::Srgb8);
    let back = PackedReader::open(&path, Some(crc)).unwrap().read_all().unwrap();
    assert_eq!(back.data, img.data);
    let eight = std::fs::metadata(&path).unwrap().len();

    img.data[100] = (img.data[100] + table[img.data[100].to_bits() as usize % 200 + 1]) * 0.5 + 1e-4;
    let (_d2, path16, _) = stored(&Source::Rgb(&img), None);
    assert_eq!(header(&path16).layout, Layout::Rgb { bits: 16 });
    let sixteen = std::fs::metadata(&path16).unwrap().len();
    assert!(2 * eight <= sixteen + 64, "8-bit {eight} bytes against 16-bit {sixteen}");
    // Only the stored regions decide: the odd value outside a target box does not count.
    let target = Rect { x: 20, y: 10, w: 10, h: 8 };
    let (_d3, boxed, _) = stored(&Source::Rgb(&img), Some(&[target]));
    assert_eq!(header(&boxed).layout, Layout::Srgb8);
}

#[test]
fn a_flipped_byte_is_caught_in_its_band_and_a_truncated_file_on_open() {
    let m = raw(64, 48, 2);
    let (_d, path, crc) = stored(&Source::Bayer(&m), None);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 2;
    bytes[last] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let mut r = PackedReader::open(&path, Some(crc)).unwrap();
    let mut out = vec![0.0; 64 * 16 * 3];
    r.read_rows(0, 16, 0, 64, &mut out).unwrap();
    match r.read_rows(32, 48, 0, 64, &mut out) {
        Err(FrameError::Checksum { row0: 40, row1: 48, .. }) => {}
        other => panic!("expected a checksum error in the last band, got {other:?}"),
    }
    std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
    assert!(matches!(PackedReader::open(&path, Some(crc)), Err(FrameError::Packed { .. })));
    std::fs::write(&path, &bytes[..20]).unwrap();
    assert!(matches!(PackedReader::open(&path, None), Err(FrameError::Packed { .. })));
    std::fs::write(&path, b"P6\n1 1\n65535\n\0\0\0\0\0\0").unwrap();
    assert!(!is_packed(&path));
}

#[test]
fn a_raw_twelve_bit_frame_takes_at_most_its_packed_size() {
    let m = raw(256, 64, 3);
    let (_d, path, _) = stored(&Source::Bayer(&m), None);
    let size = std::fs::metadata(&path).unwrap().len() as usize;
    let packed = 256 * 64 * 12 / 8;
    assert!(size < packed + 1024, "{size} bytes against {packed} packed");
}

#[test]
fn a_raw_frame_marks_a_pixel_clipped_when_a_site_its_demosaic_reads_is_at_white() {
    let mut m = raw(41, 37, 4);
    // A few sites at white, one on the frame's edge; the rest well below.
    for (x, y) in [(5u32, 6u32), (6, 6), (20, 30), (0, 12), (40, 36)] {
        m.codes[(y * 41 + x) as usize] = 4095;
    }
    let target = Rect { x: 3, y: 2, w: 30, h: 33 };
    for keep in [None, Some(&[target][..])] {
        let (_d, path, crc) = stored(&Source::Bayer(&m), keep);
        let mut r = PackedReader::open(&path, Some(crc)).unwrap();
        let rect = if keep.is_some() { target } else { Rect { x: 0, y: 0, w: 41, h: 37 } };
        let (mut y, mut marked) = (rect.y, 0);
        for rows in [1u32, 7, 16, 100] {
            let y1 = (y + rows).min(rect.y + rect.h);
            if y >= y1 {
                break;
            }
            let mut out = vec![0.0; (y1 - y) as usize * rect.w as usize * 3];
            let mut clipped = vec![9u8; (y1 - y) as usize * rect.w as usize];
            r.read_rows_clipped(y, y1, rect.x, rect.w, &mut out, Some(&mut clipped)).unwrap();
            for (i, &c) in clipped.iter().enumerate() {
                let (x, yy) = (rect.x + i as u32 % rect.w, y + i as u32 / rect.w);
                // Brute force over the stored region: the 3 × 3 sites around the pixel.
                let near = (yy.saturating_sub(1)..=yy + 1).any(|sy| {
                    (x.saturating_sub(1)..=x + 1).any(|sx| {
                        sx >= rect.x
                            && sx < rect.x + rect.w
                            && sy >= rect.y
                            && sy < rect.y + rect.h
                            && m.codes[(sy * 41 + sx) as usize] >= 4095
                    })
                });
                assert_eq!(c, if near { 0b111 } else { 0 }, "pixel ({x}, {yy})");
                marked += usize::from(near);
            }
            y = y1;
        }
        assert!(marked >= 9, "the sites at white mark their neighbours: {marked}");
    }
}
