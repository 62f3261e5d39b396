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
    #[cfg(test)]
    fn new(bytes: &'a [u8]) -> Self {
        BitReader { bytes, pos: 0, acc: 0, n: 0 }
    }

    fn refill(&mut self) {
        // Eight bytes at once where eight remain: the whole bytes that fit below the bits held,
        // as the byte loop below would add them.
        // No branch on how many: none fit when 57 or more bits are held, and then `keep` is 0.
        if let Some(word) = self.bytes.get(self.pos..self.pos + 8) {
            let take = (64 - self.n) / 8;
            let word = u64::from_be_bytes(word.try_into().expect("eight bytes"));
            let keep = word.checked_shr(self.n).unwrap_or(0) & !(u64::MAX.checked_shr(self.n + take * 8).unwrap_or(0));
            self.acc |= keep;
            self.pos += take as usize;
            self.n += take * 8;
            return;
        }
        while self.n <= 56 && self.pos < self.bytes.len() {
            self.acc |= u64::from(self.bytes[self.pos]) << (56 - self.n);
            self.pos += 1;
            self.n += 8;
        }
    }

    /// One Rice code of parameter `k` (a unary quotient of at most `limit`, then `k` bits):
    /// from the bits held when the whole code is among them (nearly always), else through
    /// [`BitReader::unary`] and [`BitReader::get`].
    #[inline]
    fn rice(&mut self, k: u32, limit: u32) -> Result<u32, CodecError> {
        if self.n < 32 {
            self.refill();
        }
        let z = self.acc.leading_zeros();
        if z + 1 + k <= self.n && z <= limit {
            // z + 1 ≤ n ≤ 64, and the shifts below take the code's bits off the top.
            let rest = (self.acc << z) << 1;
            let low = if k == 0 { 0 } else { (rest >> (64 - k)) as u32 };
            self.acc = rest.checked_shl(k).unwrap_or(0);
            self.n -= z + 1 + k;
            return Ok((z << k) | low);
        }
        let q = self.unary(limit)?;
        Ok((q << k) | self.get(k)?)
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
        (true, true) => med(
            i32::from(samples[i - layout.left]),
            i32::from(samples[i - layout.up * layout.row_len]),
            i32::from(samples[i - layout.up * layout.row_len - layout.left]),
        ),
        (true, false) => i32::from(samples[i - layout.left]),
        (false, true) => i32::from(samples[i - layout.up * layout.row_len]),
        (false, false) => 0,
    }
}

/// The median edge detector of LOCO-I from the left `a`, above `b` and above-left `c`: `min(a,
/// b)` when `c ≥ max(a, b)`, `max(a, b)` when `c ≤ min(a, b)`, else `a + b − c`, which is the
/// median of `a`, `b` and `a + b − c`, taken here without branches (the three cases follow the
/// image, which a branch predictor cannot).
#[inline]
fn med(a: i32, b: i32, c: i32) -> i32 {
    (a + b - c).max(a.min(b)).min(a.max(b))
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

/// How far [`decode_rows`] has decoded a band: its rows done, where its bits stand and the block
/// it is in, so that a later call goes on from there.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Progress {
    /// Rows decoded.
    pub rows: usize,
    pos: usize,
    acc: u64,
    n: u32,
    left_in_block: usize,
    k: u32,
}

/// Decodes a band of `out.len()` samples.
pub fn decode(bytes: &[u8], layout: &Layout, out: &mut [u16]) -> Result<(), CodecError> {
    let rows = out.len().div_ceil(layout.row_len.max(1));
    decode_rows(bytes, layout, out, rows, &mut Progress::default())
}

/// Decodes the band's rows from `progress.rows` up to `rows` into `out` (the whole band's
/// samples, the rows before `progress.rows` as an earlier call left them): a read of a band's
/// first rows decodes only those (every row is predicted from the rows above it). On success
/// `progress` stands at `rows`; on an error it is left as it was.
pub fn decode_rows(
    bytes: &[u8],
    layout: &Layout,
    out: &mut [u16],
    rows: usize,
    progress: &mut Progress,
) -> Result<(), CodecError> {
    let (&code, body) = bytes.split_first().ok_or(CodecError::Truncated)?;
    let mut r = BitReader { bytes: body, pos: progress.pos, acc: progress.acc, n: progress.n };
    let max = (1u32 << layout.bits) - 1;
    let row_len = layout.row_len;
    let (mut left_in_block, mut k) = (progress.left_in_block, progress.k);
    match code {
        PACKED => {
            let end = (rows * row_len).min(out.len());
            for s in out[(progress.rows * row_len).min(end)..end].iter_mut() {
                *s = r.get(layout.bits)? as u16;
            }
        }
        RICE => {
            let rows = rows.min(out.len() / row_len.max(1));
            // A sample's folded residual is below 2^(bits + 1).
            let limit = 1u32 << (layout.bits + 1);
            for row in progress.rows..rows {
                // The rows decoded so far, and this one: `predict`'s neighbours without its
                // index arithmetic.
                let (done, rest) = out.split_at_mut(row * row_len);
                let cur = &mut rest[..row_len];
                let above = row.checked_sub(layout.up).map(|r| &done[r * row_len..(r + 1) * row_len]);
                for x in 0..row_len {
                    if left_in_block == 0 {
                        k = r.get(K_BITS)?;
                        if k > MAX_K {
                            return Err(CodecError::OutOfRange);
                        }
                        left_in_block = BLOCK;
                    }
                    left_in_block -= 1;
                    let u = r.rice(k, limit >> k)?;
                    let a = x.checked_sub(layout.left);
                    let pred = match (a, above) {
                        (Some(xa), Some(b)) => med(i32::from(cur[xa]), i32::from(b[x]), i32::from(b[xa])),
                        (Some(xa), None) => i32::from(cur[xa]),
                        (None, Some(b)) => i32::from(b[x]),
                        (None, None) => 0,
                    };
                    let v = pred + unfold(u);
                    if v < 0 || v as u32 > max {
                        return Err(CodecError::OutOfRange);
                    }
                    cur[x] = v as u16;
                }
            }
        }
        other => return Err(CodecError::UnknownCode(other)),
    }
    *progress = Progress { rows: rows.max(progress.rows), pos: r.pos, acc: r.acc, n: r.n, left_in_block, k };
    Ok(())
}

#[cfg(test)]
mod tests;
