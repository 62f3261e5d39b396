//! Lossless codes for a band of sensor samples: bit-packed at the sensor's depth, or predicted and
//! Rice-coded where that is smaller.
//!
//! * **Packed**: each sample in `bits` bits, most significant bit first, rows back to back
//!   (12-bit codes take 1.5 bytes).
//! * **Rice** (the LOCO-I / lossless-JPEG scheme, kept simple): each sample `v` is predicted from
//!   its same-colour neighbours to the left `a`, above `b` and above-left `c` by the median
//!   edge detector `p = median(a, b, a + b − c)` (one neighbour: that one; none: 0), the
//!   residual `e = v − p` is folded to `u = 2e` (`e ≥ 0`) or `−2e − 1`, and each block of
//!   [`BLOCK`] residuals is written with the Rice parameter `k` that codes it shortest: `u >> k`
//!   as zeros ended by a one, then the low `k` bits. On residuals of noise with deviation σ this
//!   costs about `log₂ σ + 2` bits a sample, against `bits` packed.
//!
//! A band's first byte names its code; [`encode`] keeps whichever is shorter, so a band never
//! takes more than one byte over packed. Decoding checks every bound: a corrupt band is an error,
//! never a panic or a runaway loop.

/// Residuals per Rice parameter.
pub const BLOCK: usize = 32;
const PACKED: u8 = 0;
const RICE: u8 = 1;
/// Bits that hold a block's Rice parameter (0..=17).
const K_BITS: u32 = 5;
const MAX_K: u32 = 17;

/// How the samples of a band lie: `row_len` samples a row, a sample's same-colour neighbour
/// `left` samples to the left and `up` rows above (Bayer: 2 and 2; interleaved RGB: 3 and 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub bits: u32,
    pub row_len: usize,
    pub left: usize,
    pub up: usize,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    #[error("the band ends early")]
    Truncated,
    #[error("the band has an unknown code {0}")]
    UnknownCode(u8),
    #[error("the band holds a sample that does not fit its bit depth")]
    OutOfRange,
}

/// Writes bits most significant first.
struct BitWriter {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl BitWriter {
    fn new(out: Vec<u8>) -> Self {
        BitWriter { out, acc: 0, n: 0 }
    }

    /// Appends the low `count` (≤ 32) bits of `value`.
    fn put(&mut self, value: u32, count: u32) {
        debug_assert!(count <= 32);
        if count == 0 {
            return;
        }
        self.acc = (self.acc << count) | u64::from(value) & ((1u64 << count) - 1);
        self.n += count;
        while self.n >= 8 {
            self.n -= 8;
            self.out.push((self.acc >> self.n) as u8);
        }
    }

    /// `q` zeros then a one.
    fn unary(&mut self, mut q: u32) {
        while q >= 32 {
            self.put(0, 32);
            q -= 32;
        }
        self.put(1, q + 1);
    }

    fn finish(mut self) -> Vec<u8> {
        if self.n > 0 {
            let pad = 8 - self.n;
            self.put(0, pad);
        }
        self.out
    }
}

/// Reads bits most significant first, failing past the end.
struct BitReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    acc: u64,
    n: u32,
}

impl<'a> BitReader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        BitReader { bytes, pos: 0, acc: 0, n: 0 }
    }

    fn refill(&mut self) {
        while self.n <= 56 && self.pos < self.bytes.len() {
            self.acc |= u64::from(self.bytes[self.pos]) << (56 - self.n);
            self.pos += 1;
            self.n += 8;
        }
    }

    fn get(&mut self, count: u32) -> Result<u32, CodecError> {
        if count == 0 {
            return Ok(0);
        }
        if self.n < count {
            self.refill();
            if self.n < count {
                return Err(CodecError::Truncated);
            }
        }
        let v = (self.acc >> (64 - count)) as u32;
        self.acc = self.acc.checked_shl(count).unwrap_or(0);
        self.n -= count;
        Ok(v)
    }

    /// Counts zeros up to a one (consumed), at most `limit`.
    fn unary(&mut self, limit: u32) -> Result<u32, CodecError> {
        let mut q = 0;
        loop {
            if self.n == 0 {
                self.refill();
                if self.n == 0 {
                    return Err(CodecError::Truncated);
                }
            }
            let z = self.acc.leading_zeros().min(self.n);
            q += z;
            if q > limit {
                return Err(CodecError::OutOfRange);
            }
            if z < self.n {
                // z + 1 may be 64 (a one in the last bit of a full accumulator).
                self.acc = self.acc.checked_shl(z + 1).unwrap_or(0);
                self.n -= z + 1;
                return Ok(q);
            }
            self.acc = 0;
            self.n = 0;
        }
    }
}

/// The median edge detector on the same-colour neighbours of sample `i` of row `r`.
#[inline]
fn predict(samples: &[u16], layout: &Layout, r: usize, x: usize) -> i32 {
    let i = r * layout.row_len + x;
    let has_a = x >= layout.left;
    let has_b = r >= layout.up;
    match (has_a, has_b) {
        (true, true) => {
            let a = i32::from(samples[i - layout.left]);
            let b = i32::from(samples[i - layout.up * layout.row_len]);
            let c = i32::from(samples[i - layout.up * layout.row_len - layout.left]);
            if c >= a.max(b) {
                a.min(b)
            } else if c <= a.min(b) {
                a.max(b)
            } else {
                a + b - c
            }
        }
        (true, false) => i32::from(samples[i - layout.left]),
        (false, true) => i32::from(samples[i - layout.up * layout.row_len]),
        (false, false) => 0,
    }
}

#[inline]
fn fold(e: i32) -> u32 {
    ((e << 1) ^ (e >> 31)) as u32
}

#[inline]
fn unfold(u: u32) -> i32 {
    ((u >> 1) as i32) ^ -((u & 1) as i32)
}

/// Bytes a band of `samples` takes packed, its code byte included.
pub fn packed_len(samples: usize, bits: u32) -> usize {
    1 + (samples * bits as usize).div_ceil(8)
}

/// Encodes a band (`samples.len()` a multiple of `layout.row_len`), appending to `out`; keeps the
/// shorter of the Rice and packed codes.
pub fn encode(samples: &[u16], layout: &Layout, out: &mut Vec<u8>) {
    debug_assert_eq!(samples.len() % layout.row_len.max(1), 0);
    let start = out.len();
    *out = encode_rice(samples, layout, std::mem::take(out));
    if out.len() - start >= packed_len(samples.len(), layout.bits) {
        out.truncate(start);
        *out = encode_packed(samples, layout.bits, std::mem::take(out));
    }
}

/// The packed code of `samples`.
pub fn encode_packed(samples: &[u16], bits: u32, mut out: Vec<u8>) -> Vec<u8> {
    out.push(PACKED);
    let mut w = BitWriter::new(out);
    for &s in samples {
        w.put(u32::from(s), bits);
    }
    w.finish()
}

fn encode_rice(samples: &[u16], layout: &Layout, mut out: Vec<u8>) -> Vec<u8> {
    out.push(RICE);
    let mut w = BitWriter::new(out);
    let rows = samples.len() / layout.row_len.max(1);
    let mut folded = Vec::with_capacity(samples.len());
    for r in 0..rows {
        for x in 0..layout.row_len {
            let v = i32::from(samples[r * layout.row_len + x]);
            folded.push(fold(v - predict(samples, layout, r, x)));
        }
    }
    for block in folded.chunks(BLOCK) {
        let k = best_k(block);
        w.put(k, K_BITS);
        for &u in block {
            w.unary(u >> k);
            w.put(u, k);
        }
    }
    w.finish()
}

/// The Rice parameter that codes `block` in the fewest bits.
fn best_k(block: &[u32]) -> u32 {
    let cost = |k: u32| block.iter().map(|&u| u64::from(u >> k) + 1 + u64::from(k)).sum::<u64>();
    // The sum of quotients halves with each k, so the cost is convex in k: walk down from the
    // mean's order of magnitude.
    let mean = block.iter().map(|&u| u64::from(u)).sum::<u64>() / block.len().max(1) as u64;
    let mut k = (64 - mean.leading_zeros()).min(MAX_K);
    while k > 0 && cost(k - 1) <= cost(k) {
        k -= 1;
    }
    while k < MAX_K && cost(k + 1) < cost(k) {
        k += 1;
    }
    k
}

/// Decodes a band of `out.len()` samples.
pub fn decode(bytes: &[u8], layout: &Layout, out: &mut [u16]) -> Result<(), CodecError> {
    let (&code, body) = bytes.split_first().ok_or(CodecError::Truncated)?;
    let mut r = BitReader::new(body);
    let max = (1u32 << layout.bits) - 1;
    match code {
        PACKED => {
            for s in out.iter_mut() {
                *s = r.get(layout.bits)? as u16;
            }
            Ok(())
        }
        RICE => {
            let rows = out.len() / layout.row_len.max(1);
            // A sample's folded residual is below 2^(bits + 1).
            let limit = 1u32 << (layout.bits + 1);
            let mut left_in_block = 0;
            let mut k = 0;
            for row in 0..rows {
                for x in 0..layout.row_len {
                    if left_in_block == 0 {
                        k = r.get(K_BITS)?;
                        if k > MAX_K {
                            return Err(CodecError::OutOfRange);
                        }
                        left_in_block = BLOCK;
                    }
                    left_in_block -= 1;
                    let q = r.unary(limit >> k)?;
                    let u = (q << k) | r.get(k)?;
                    let v = predict(out, layout, row, x) + unfold(u);
                    if v < 0 || v as u32 > max {
                        return Err(CodecError::OutOfRange);
                    }
                    out[row * layout.row_len + x] = v as u16;
                }
            }
            Ok(())
        }
        other => Err(CodecError::UnknownCode(other)),
    }
}

#[cfg(test)]
mod tests {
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
                for s in [samples.clone(), noisy(rows, lay.row_len, bits, 3.0, 1), vec![max as u16; rows * lay.row_len]]
                {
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
}
