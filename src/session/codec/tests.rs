use super::*;
use crate::rng::Rng;

fn layout(bits: u32, row_len: usize, left: usize, up: usize) -> Layout {
    Layout { bits, row_len, left, up }
}

/// A smooth gradient plus Gaussian-ish noise of deviation `sigma`, clipped to the depth.
fn noisy(rows: usize, row_len: usize, bits: u32, sigma: f64, seed: u64) -> Vec<u16> {
    let mut rng = Rng::new(seed);
    let max = f64::from((1u32 << bits) - 1);
    (0..rows * row_len)
        .map(|i| {
            let (r, x) = ((i / row_len) as f64, (i % row_len) as f64);
            let base = max * (0.2 + 0.5 * (x / row_len as f64) + 0.1 * (r / rows as f64).sin());
            let n: f64 = (0..4).map(|_| rng.uniform() - 0.5).sum::<f64>() * sigma * 1.732;
            (base + n).round().clamp(0.0, max) as u16
        })
        .collect()
}

#[test]
fn every_depth_and_layout_round_trips_exactly_including_the_extremes() {
    let mut rng = Rng::new(7);
    for bits in 1..=16u32 {
        let max = (1u32 << bits) - 1;
        for lay in [layout(bits, 30, 2, 2), layout(bits, 30, 3, 1), layout(bits, 7, 1, 1)] {
            let rows = 5;
            let mut samples: Vec<u16> =
                (0..rows * lay.row_len).map(|_| (rng.uniform() * f64::from(max + 1)) as u16).collect();
            samples[0] = max as u16;
            samples[1] = 0;
            samples[lay.row_len] = max as u16;
            for s in [samples.clone(), noisy(rows, lay.row_len, bits, 3.0, 1), vec![max as u16; rows * lay.row_len]] {
                let mut bytes = vec![0xAB];
                encode(&s, &lay, &mut bytes);
                assert_eq!(bytes[0], 0xAB, "encode appends");
                assert!(bytes.len() - 1 <= packed_len(s.len(), bits), "never longer than packed");
                let mut back = vec![0u16; s.len()];
                decode(&bytes[1..], &lay, &mut back).unwrap();
                assert_eq!(back, s, "bits {bits}, layout {lay:?}");
                let packed = encode_packed(&s, bits, Vec::new());
                decode(&packed, &lay, &mut back).unwrap();
                assert_eq!(back, s);
            }
        }
    }
}

#[test]
fn unary_runs_of_every_length_end_at_every_bit_of_the_reader() {
    for offset in 0..64u32 {
        for q in [0u32, 1, 7, 31, 32, 62, 63, 64, 65, 100] {
            let mut w = BitWriter::new(Vec::new());
            w.put(0x5555_5555, offset.min(32));
            w.put(0, offset.saturating_sub(32));
            w.unary(q);
            w.put(0b101, 3);
            let bytes = w.finish();
            let mut r = BitReader::new(&bytes);
            r.get(offset.min(32)).unwrap();
            r.get(offset.saturating_sub(32)).unwrap();
            assert_eq!(r.unary(1000), Ok(q), "offset {offset}, run {q}");
            assert_eq!(r.get(3), Ok(0b101));
        }
    }
}

#[test]
fn twelve_bit_codes_pack_into_one_and_a_half_bytes() {
    let s = vec![0xABCu16, 0x123, 0xFFF, 0x000];
    let packed = encode_packed(&s, 12, Vec::new());
    assert_eq!(packed, vec![PACKED, 0xAB, 0xC1, 0x23, 0xFF, 0xF0, 0x00]);
    assert_eq!(packed.len(), packed_len(4, 12));
}

#[test]
fn rice_costs_near_the_noise_entropy_on_noisy_sensor_rows() {
    // Uniform-sum noise of σ = 8 codes at 12 bits: the residual of the median predictor has a
    // deviation of about 1.5σ, whose entropy is near log₂(1.5σ √(2πe)) ≈ 5.6 bits.
    let lay = layout(12, 2592, 2, 2);
    let s = noisy(16, 2592, 12, 8.0, 3);
    let mut bytes = Vec::new();
    encode(&s, &lay, &mut bytes);
    let bits_per_sample = (bytes.len() * 8) as f64 / s.len() as f64;
    assert_eq!(bytes[0], RICE);
    assert!(bits_per_sample > 5.0 && bits_per_sample < 7.5, "{bits_per_sample} bits a sample");
    // Pure noise over the whole range does not compress: packed is kept.
    let mut rng = Rng::new(5);
    let random: Vec<u16> = (0..16 * 64).map(|_| (rng.uniform() * 4096.0) as u16).collect();
    let mut bytes = Vec::new();
    encode(&random, &layout(12, 64, 2, 2), &mut bytes);
    assert_eq!((bytes[0], bytes.len()), (PACKED, packed_len(random.len(), 12)));
}

#[test]
fn corrupt_and_truncated_bands_are_errors_not_panics() {
    let lay = layout(12, 64, 2, 2);
    let s = noisy(8, 64, 12, 4.0, 9);
    let mut bytes = Vec::new();
    encode(&s, &lay, &mut bytes);
    let mut out = vec![0u16; s.len()];
    assert_eq!(decode(&bytes[..bytes.len() / 2], &lay, &mut out), Err(CodecError::Truncated));
    assert_eq!(decode(&[], &lay, &mut out), Err(CodecError::Truncated));
    assert_eq!(decode(&[9, 0, 0], &lay, &mut out), Err(CodecError::UnknownCode(9)));
    // All zeros after the code: an endless unary run, stopped at its bound.
    let zeros = vec![RICE, 0b0000_0000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
    assert!(decode(&zeros, &lay, &mut out).is_err());
    // Flipping any one byte never panics (it may decode to other values: the CRC catches those).
    let mut rng = Rng::new(2);
    for _ in 0..200 {
        let mut bad = bytes.clone();
        let i = 1 + (rng.uniform() * (bad.len() - 1) as f64) as usize;
        bad[i] ^= 1 << (rng.uniform() * 8.0) as u32;
        let _ = decode(&bad, &lay, &mut out);
    }
}

#[test]
fn a_band_decoded_a_few_rows_at_a_time_is_the_band_decoded_at_once() {
    for (bits, sigma) in [(16u32, 40.0), (12, 3.0), (8, 0.5)] {
        for lay in [layout(bits, 30, 3, 1), layout(bits, 24, 2, 2)] {
            let rows = 7;
            let s = noisy(rows, lay.row_len, bits, sigma, u64::from(bits));
            for bytes in [
                {
                    let mut b = Vec::new();
                    encode(&s, &lay, &mut b);
                    b
                },
                encode_packed(&s, bits, Vec::new()),
            ] {
                for steps in [vec![1, 2, 7], vec![3, 3, 7], vec![7], vec![2, 1, 5, 6, 7]] {
                    let mut back = vec![0u16; s.len()];
                    let mut progress = Progress::default();
                    for &upto in &steps {
                        decode_rows(&bytes, &lay, &mut back, upto, &mut progress).unwrap();
                        let done = progress.rows * lay.row_len;
                        assert_eq!(progress.rows, upto.max(progress.rows));
                        assert_eq!(&back[..done], &s[..done], "bits {bits} steps {steps:?}");
                    }
                    assert_eq!(back, s);
                }
            }
            // An error leaves the progress where it stood.
            let mut cut = Vec::new();
            encode(&s, &lay, &mut cut);
            cut.truncate(cut.len() / 2);
            let (mut back, mut progress) = (vec![0u16; s.len()], Progress::default());
            decode_rows(&cut, &lay, &mut back, 1, &mut progress).unwrap();
            let before = progress;
            assert!(decode_rows(&cut, &lay, &mut back, rows, &mut progress).is_err());
            assert_eq!(progress, before);
        }
    }
}

/// The branchless predictor is LOCO-I's three cases, on every triple of a small range and on
/// the extremes of 16-bit samples.
#[test]
fn the_median_edge_detector_is_locos_three_cases() {
    let cases = |a: i32, b: i32, c: i32| {
        if c >= a.max(b) {
            a.min(b)
        } else if c <= a.min(b) {
            a.max(b)
        } else {
            a + b - c
        }
    };
    let values: Vec<i32> = (-6..=6).chain([0, 1, 65534, 65535]).collect();
    for &a in &values {
        for &b in &values {
            for &c in &values {
                assert_eq!(med(a, b, c), cases(a, b, c), "({a}, {b}, {c})");
            }
        }
    }
}
