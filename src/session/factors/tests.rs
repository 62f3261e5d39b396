//! Tests of [`super`].
use crate::base::Rect;
use crate::sensor::profile::Cfa;

use super::*;

fn tiny_prior() -> ChannelPrior {
    let (n, m) = (3, 2);
    let v = vec![0.5, -0.25, 0.125];
    let v_sum = vec![v.iter().sum()];
    ChannelPrior { n, m, mean: vec![0.1, 0.2], u: vec![0.6, 0.8], sigma: vec![2.0], v, v_sum, total_variance: 5.0 }
}

fn meta(region: Rect, k: usize) -> FactorMeta {
    FactorMeta {
        n: 3,
        k,
        ranks: vec![k; CHANNELS],
        m: 2,
        region,
        prior_crc: 0,
        b_crc: 0,
        mean_crc: 0,
        sigma1: vec![2.0; CHANNELS],
        energy: vec![0.8; CHANNELS],
        b_layout: String::new(),
        session_eta: Some(1e-3),
        loo_eta: None,
        eta_curve: Vec::new(),
        clip: None,
        rank_curve: Vec::new(),
        clip_eta: None,
        clip_curve: Vec::new(),
        mosaic: None,
    }
}

#[test]
fn the_writer_and_reader_agree_band_by_band_and_catch_damage() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path();
    // Five pixels a row (a padded block), rank 2, bands of 2 and 1 rows.
    let (region, k) = (Rect { x: 0, y: 0, w: 5, h: 3 }, 2);
    let bands: Vec<(Vec<i16>, Vec<f32>)> = [2usize, 1]
        .iter()
        .enumerate()
        .map(|(t, &rows)| {
            let b = (0..b_len(rows, 5, k)).map(|i| (i as i16).wrapping_mul(37) - 100 * t as i16).collect();
            let mean = (0..rows * 5 * CHANNELS).map(|i| i as f32 * 0.01 + t as f32).collect();
            (b, mean)
        })
        .collect();
    let priors = vec![tiny_prior(); CHANNELS];
    let mut w = FactorWriter::create(session).unwrap();
    for (b, m) in &bands {
        w.write_band(b, m).unwrap();
    }
    let written = w.commit(&priors, meta(region, k)).unwrap();
    assert_eq!(written.b_layout, B_LAYOUT);
    assert!(!session.join(NEW_DIR).exists(), "swapped in");
    assert_eq!(load_meta(session).unwrap(), written);
    assert_eq!(load_priors(session, &written).unwrap(), priors);

    type Bands = Vec<(Vec<i16>, Vec<f32>)>;
    let read_all = |meta: &FactorMeta| -> Result<Bands, Damaged> {
        let mut r = FactorReader::open(session, meta).unwrap();
        let mut out = Vec::new();
        for rows in [2usize, 1] {
            let (mut b, mut m) = (Vec::new(), Vec::new());
            r.read_band(rows, &mut b, &mut m)?;
            out.push((b, m));
        }
        r.finish()?;
        Ok(out)
    };
    assert_eq!(read_all(&written).unwrap(), bands);

    // One flipped byte in B: caught by the checksum at the end.
    let b_path = session.join(DIR).join(B_FILE);
    let mut bytes = std::fs::read(&b_path).unwrap();
    bytes[7] ^= 0x40;
    std::fs::write(&b_path, &bytes).unwrap();
    let e = read_all(&written).unwrap_err();
    assert_eq!((e.path, e.why), (b_path.clone(), "checksum mismatch"));
    // A truncated mean image: caught where it runs out.
    bytes[7] ^= 0x40;
    std::fs::write(&b_path, &bytes).unwrap();
    let mean_path = session.join(DIR).join(MEAN_FILE);
    let m = std::fs::read(&mean_path).unwrap();
    std::fs::write(&mean_path, &m[..m.len() - 4]).unwrap();
    let e = read_all(&written).unwrap_err();
    assert_eq!((e.path, e.why), (mean_path, "shorter than its header says"));
}

/// Factors an earlier build wrote as `(channel, j, lane)` read back rearranged, value for
/// value, at an odd rank (which the current layout pads).
#[test]
fn factors_in_the_earlier_layout_read_back_rearranged() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path();
    let (width, rows, k) = (11usize, 3usize, 3usize);
    let region = Rect { x: 0, y: 0, w: width as u32, h: rows as u32 };
    let value = |row: usize, col: usize, c: usize, j: usize| (((row * 31 + col) * 7 + c) * 5 + j) as i16 - 300;
    let bpr = blocks_per_row(width);
    let mut legacy = vec![0i16; rows * bpr * LANES * CHANNELS * k];
    let mut want = vec![0i16; b_len(rows, width, k)];
    for row in 0..rows {
        for col in 0..width {
            for c in 0..CHANNELS {
                for j in 0..k {
                    let block = row * bpr + col / LANES;
                    legacy[((block * CHANNELS + c) * k + j) * LANES + col % LANES] = value(row, col, c, j);
                    want[b_index(row, col, width, c, j, k)] = value(row, col, c, j);
                }
            }
        }
    }
    let mean: Vec<f32> = (0..rows * width * CHANNELS).map(|i| i as f32).collect();
    let mut w = FactorWriter::create(session).unwrap();
    w.write_band(&legacy, &mean).unwrap();
    let mut written = w.commit(&vec![tiny_prior(); CHANNELS], meta(region, k)).unwrap();
    written.b_layout = LEGACY_B_LAYOUT.to_owned();
    save_meta(&session.join(DIR), &written).unwrap();

    let loaded = load_meta(session).unwrap();
    assert_eq!(loaded.b_layout, LEGACY_B_LAYOUT);
    let mut r = FactorReader::open(session, &loaded).unwrap();
    let (mut b, mut m) = (Vec::new(), Vec::new());
    r.read_band(rows, &mut b, &mut m).unwrap();
    r.finish().unwrap();
    assert_eq!(b, want);
    assert_eq!(m, mean);

    // A layout no build wrote is refused, with the fix.
    written.b_layout = "rows-of-something".to_owned();
    save_meta(&session.join(DIR), &written).unwrap();
    let e = load_meta(session).unwrap_err().to_string();
    assert!(e.contains("run `probelight train` again"), "{e}");
}

/// Mosaic factors (one value a sample, [`MOSAIC_B_LAYOUT`]) read back band by band over the
/// plane's width; a flipped byte is refused by the checksum, and the layout without its
/// mosaic record is refused as unreadable.
#[test]
fn mosaic_factors_read_back_and_a_damaged_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path();
    let (plane, k) = (Rect { x: 3, y: 2, w: 9, h: 3 }, 3);
    let region = Rect { x: 4, y: 3, w: 7, h: 1 };
    let band: Vec<i16> = (0..plane::b_len(3, 9, k)).map(|i| (i as i16).wrapping_mul(53) - 999).collect();
    let mean: Vec<f32> = (0..27).map(|i| i as f32 * 0.5 - 2.0).collect();
    let mut w = FactorWriter::create(session).unwrap();
    w.write_band(&band, &mean).unwrap();
    let mosaic = MosaicFactors { plane, cfa: Cfa::Gbrg, colour_matrix: None, range: [(-0.1, 2.0); CHANNELS] };
    let meta = FactorMeta { mosaic: Some(mosaic.clone()), ..meta(region, k) };
    let written = w.commit(&vec![tiny_prior(); CHANNELS], meta).unwrap();
    assert_eq!(written.b_layout, MOSAIC_B_LAYOUT);
    assert_eq!(load_meta(session).unwrap(), written);
    // The plane's corner (3, 2) of GBRG: row 2 is G B G B…, starting at an odd column.
    assert_eq!(mosaic.cell(), [[2, 1], [1, 0]]);
    let read = |meta: &FactorMeta| -> Result<(Vec<i16>, Vec<f32>), Damaged> {
        let mut r = FactorReader::open(session, meta).unwrap();
        let (mut b, mut m, mut b2, mut m2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        r.read_band(2, &mut b, &mut m)?;
        r.read_band(1, &mut b2, &mut m2)?;
        r.finish()?;
        b.extend(b2);
        m.extend(m2);
        Ok((b, m))
    };
    assert_eq!(read(&written).unwrap(), (band, mean));
    let b_path = session.join(DIR).join(B_FILE);
    let mut bytes = std::fs::read(&b_path).unwrap();
    bytes[11] ^= 0x08;
    std::fs::write(&b_path, &bytes).unwrap();
    let e = read(&written).unwrap_err();
    assert_eq!((e.path, e.why), (b_path, "checksum mismatch"));

    let orphan = FactorMeta { mosaic: None, ..written };
    save_meta(&session.join(DIR), &orphan).unwrap();
    assert!(load_meta(session).unwrap_err().to_string().contains("run `probelight train` again"));
}
