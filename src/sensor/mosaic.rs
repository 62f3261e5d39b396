//! A Bayer mosaic to linear RGB relative to white: black and white level from the sensor
//! profile, bilinear demosaicing (each missing colour is the mean of its nearest same-colour
//! neighbours), white balance gains, then the profile's colour matrix.

use super::profile::{Cfa, SensorProfile};
use crate::base::{LinearImage, Rect};

/// Demosaics a raw frame given as codes, row-major.
pub fn demosaic(raw: &[u16], width: u32, height: u32, profile: &SensorProfile, gains: [f64; 2]) -> LinearImage {
    assert_eq!(raw.len(), width as usize * height as usize);
    let mut out = LinearImage::new(width, height);
    let all = Rect { x: 0, y: 0, w: width, h: height };
    demosaic_window(raw, all, all, profile, gains, &mut out.data);
    out
}

/// Demosaics the pixels `out_rect` of a frame from the codes of the window `win` of it (frame
/// coordinates, `win` row-major in `codes`) into `out` (`out_rect` row-major, RGB). Neighbours
/// outside `win` count as missing, as those outside the frame do, so where `win` holds every
/// neighbour of `out_rect` that the frame has, the result is the whole frame's [`demosaic`],
/// value for value.
pub fn demosaic_window(
    codes: &[u16],
    win: Rect,
    out_rect: Rect,
    profile: &SensorProfile,
    gains: [f64; 2],
    out: &mut [f32],
) {
    assert_eq!(codes.len(), win.w as usize * win.h as usize);
    // Every code's value relative to white, once per code of the window: through a table of the
    // codes up to the largest where that is shorter than the window (a whole frame), directly
    // otherwise (a few rows of 16-bit codes); the values are `normalise`'s either way.
    let max_code = usize::from(codes.iter().copied().max().unwrap_or(0));
    let values: Vec<f32> = if max_code < codes.len() {
        let table: Vec<f32> = (0..=max_code).map(|c| profile.normalise(c as f64)).collect();
        codes.iter().map(|&c| table[usize::from(c)]).collect()
    } else {
        codes.iter().map(|&c| profile.normalise(f64::from(c))).collect()
    };
    let wb = [gains[0] as f32, 1.0, gains[1] as f32];
    demosaic_values(&values, win, out_rect, profile.cfa, profile.colour_matrix, wb, out);
}

/// [`demosaic_window`] on values already relative to white (`values`: the window `win`,
/// row-major), each missing colour the mean of its nearest same-colour neighbours times
/// `wb[colour]`, then the colour matrix `matrix` ([`apply_matrix`]). Linear in `values` but for the matrix's
/// clip at 0: the demosaic of a sum of mosaics is the sum of their demosaics where it does not
/// bite, which lets relighting run in the mosaic (`crate::pipeline::relight::mosaic`).
pub fn demosaic_values(
    values: &[f32],
    win: Rect,
    out_rect: Rect,
    cfa: Cfa,
    matrix: Option<[[f64; 3]; 3]>,
    wb: [f32; 3],
    out: &mut [f32],
) {
    assert_eq!(values.len(), win.w as usize * win.h as usize);
    assert_eq!(out.len(), out_rect.w as usize * out_rect.h as usize * 3);
    let (wx0, wy0) = (i64::from(win.x), i64::from(win.y));
    let (wx1, wy1) = (wx0 + i64::from(win.w), wy0 + i64::from(win.h));
    let cell = [[cfa.colour_at(0, 0), cfa.colour_at(1, 0)], [cfa.colour_at(0, 1), cfa.colour_at(1, 1)]];
    let colour = |x: i64, y: i64| cell[(y & 1) as usize][(x & 1) as usize];
    let stride = win.w as usize;
    let w_out = out_rect.w as usize;
    for (row, y) in (out_rect.y..out_rect.y + out_rect.h).enumerate() {
        let y = i64::from(y);
        let out_row = &mut out[row * w_out * 3..(row + 1) * w_out * 3];
        // The pixels whose whole neighbourhood is in the window: the interior rule, the same
        // sums in the same order as the edge rule's.
        let (x0, x1) = (i64::from(out_rect.x), i64::from(out_rect.x + out_rect.w));
        let (ia, ib) = if y > wy0 && y + 1 < wy1 { (x0.max(wx0 + 1), x1.min(wx1 - 1)) } else { (x0, x0) };
        let ib = ib.max(ia);
        if ib > ia {
            let r = (y - wy0) as usize;
            let rows = [
                &values[(r - 1) * stride..r * stride],
                &values[r * stride..(r + 1) * stride],
                &values[(r + 1) * stride..(r + 2) * stride],
            ];
            let lanes = Interior { row: cell[(y & 1) as usize], other: cell[((y + 1) & 1) as usize], wb, x0: wx0 };
            let dst = &mut out_row[(ia - x0) as usize * 3..(ib - x0) as usize * 3];
            lanes.run(rows, ia, ib, dst);
            if matrix.is_some() {
                dst.chunks_exact_mut(3)
                    .for_each(|px| px.copy_from_slice(&matrix_applied(matrix, [px[0], px[1], px[2]])));
            }
        }
        for x in (x0..ia).chain(ib..x1) {
            let mut sum = [0.0f32; 3];
            let mut count = [0u32; 3];
            let own = colour(x, y);
            // Neighbours in the order dy = -1..=1, dx = -1..=1, those outside the window
            // missing; the pixel's own colour comes from itself only.
            for dy in -1i64..=1 {
                let ny = y + dy;
                if ny < wy0 || ny >= wy1 {
                    continue;
                }
                let base = (ny - wy0) as usize * stride;
                for dx in -1i64..=1 {
                    let nx = x + dx;
                    if nx < wx0 || nx >= wx1 {
                        continue;
                    }
                    let c = colour(nx, ny);
                    if c == own && (dx != 0 || dy != 0) {
                        continue;
                    }
                    sum[c] += values[base + (nx - wx0) as usize];
                    count[c] += 1;
                }
            }
            let mut rgb = [0.0f32; 3];
            for c in 0..3 {
                rgb[c] = if count[c] > 0 { sum[c] / count[c] as f32 * wb[c] } else { 0.0 };
            }
            let i = (x - x0) as usize * 3;
            out_row[i..i + 3].copy_from_slice(&matrix_applied(matrix, rgb));
        }
    }
}

/// The demosaic of a row's pixels whose 3 × 3 neighbourhood is all in the window: by the
/// pixel's colour, its own value; for green, the other colour of its row from the left and
/// right, the third from above and below; for red or blue, green from its four sides and the
/// other from its four corners. The sums run in the edge rule's order (rows above first, left
/// to right), and a mean of 1, 2 or 4 is a product with the power of two: the same values, bit
/// for bit.
struct Interior {
    /// The colours of this row's even and odd columns, and of the rows above and below.
    row: [usize; 2],
    other: [usize; 2],
    wb: [f32; 3],
    /// The window's first column.
    x0: i64,
}

impl Interior {
    fn run(&self, [up, mid, down]: [&[f32]; 3], xa: i64, xb: i64, out: &mut [f32]) {
        for (x, px) in (xa..xb).zip(out.chunks_exact_mut(3)) {
            let p = (x & 1) as usize;
            let i = (x - self.x0) as usize;
            let (own, side, vert) = (self.row[p], self.row[1 - p], self.other[p]);
            let mut rgb = [0.0f32; 3];
            rgb[own] = mid[i];
            if own == 1 {
                rgb[side] = (mid[i - 1] + mid[i + 1]) * 0.5;
                rgb[vert] = (up[i] + down[i]) * 0.5;
            } else {
                rgb[1] = (((up[i] + mid[i - 1]) + mid[i + 1]) + down[i]) * 0.25;
                rgb[self.other[1 - p]] = (((up[i - 1] + up[i + 1]) + down[i - 1]) + down[i + 1]) * 0.25;
            }
            for c in 0..3 {
                px[c] = rgb[c] * self.wb[c];
            }
        }
    }
}

/// The sensor's colour matrix (camera RGB to linear sRGB primaries) applied to `rgb`, negative
/// results clipped to 0.
pub fn apply_matrix(profile: &SensorProfile, rgb: [f32; 3]) -> [f32; 3] {
    matrix_applied(profile.colour_matrix, rgb)
}

/// `matrix` (row-major, camera RGB to linear sRGB; `None`: the identity) applied to `rgb`,
/// negative results clipped to 0.
pub fn matrix_applied(matrix: Option<[[f64; 3]; 3]>, rgb: [f32; 3]) -> [f32; 3] {
    match matrix {
        None => rgb,
        Some(m) => {
            let m = nalgebra::Matrix3::from_fn(|r, c| m[r][c] as f32);
            (m * nalgebra::Vector3::from(rgb)).map(|v| v.max(0.0)).into()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demosaicing_a_smooth_image_recovers_it() {
        let p = SensorProfile {
            name: "t".into(),
            bits: 12,
            black_level: 256.0,
            white_level: 4095.0,
            cfa: Cfa::Rggb,
            colour_matrix: None,
        };
        let (w, h) = (32u32, 24u32);
        let truth = |x: u32, y: u32| [0.2 + 0.01 * x as f32, 0.5 - 0.01 * y as f32, 0.3 + 0.004 * (x + y) as f32];
        let raw: Vec<u16> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let v = truth(x, y)[p.cfa.colour_at(x, y)];
                (f64::from(v) * (p.white_level - p.black_level) + p.black_level).round() as u16
            })
            .collect();
        let img = demosaic(&raw, w, h, &p, [1.0, 1.0]);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let (got, want) = (img.pixel(x, y), truth(x, y));
                for c in 0..3 {
                    assert!((got[c] - want[c]).abs() < 2e-3, "({x},{y}) c{c}: {} vs {}", got[c], want[c]);
                }
            }
        }
        // White balance scales red and blue.
        let wb = demosaic(&raw, w, h, &p, [2.0, 0.5]);
        assert!((wb.pixel(5, 5)[0] - 2.0 * img.pixel(5, 5)[0]).abs() < 1e-5);
    }

    /// The interior rule (every neighbour in the window) is the edge rule's mean of same-colour
    /// neighbours, bit for bit, at every CFA order and window offset; the reference here takes
    /// every pixel through the plain rule.
    #[test]
    fn the_interior_rule_is_the_plain_mean_of_neighbours_bit_for_bit() {
        let mut rng = crate::rng::Rng::new(4);
        for cfa in [Cfa::Rggb, Cfa::Bggr, Cfa::Grbg, Cfa::Gbrg] {
            for (wx, wy) in [(0u32, 0u32), (3, 2), (5, 7)] {
                let win = Rect { x: wx, y: wy, w: 11, h: 7 };
                let values: Vec<f32> = (0..77).map(|_| rng.uniform() as f32 * 1.5 - 0.1).collect();
                let wb = [1.7, 1.0, 1.3];
                let mut got = vec![0.0f32; 77 * 3];
                demosaic_values(&values, win, win, cfa, None, wb, &mut got);
                for y in 0..7i64 {
                    for x in 0..11i64 {
                        let colour =
                            |x: i64, y: i64| cfa.colour_at((x + i64::from(wx)) as u32, (y + i64::from(wy)) as u32);
                        let (mut sum, mut count) = ([0.0f32; 3], [0u32; 3]);
                        for (dy, dx) in (-1..=1i64).flat_map(|dy| (-1..=1i64).map(move |dx| (dy, dx))) {
                            let (nx, ny) = (x + dx, y + dy);
                            let own = (dx, dy) == (0, 0);
                            if !(0..11).contains(&nx)
                                || !(0..7).contains(&ny)
                                || (!own && colour(nx, ny) == colour(x, y))
                            {
                                continue;
                            }
                            sum[colour(nx, ny)] += values[(ny * 11 + nx) as usize];
                            count[colour(nx, ny)] += 1;
                        }
                        for c in 0..3 {
                            let want = if count[c] > 0 { sum[c] / count[c] as f32 * wb[c] } else { 0.0 };
                            let at = (y * 11 + x) as usize * 3 + c;
                            assert_eq!(got[at].to_bits(), want.to_bits(), "{cfa:?} at ({x}, {y}) c{c}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_colour_matrix_maps_rows_to_outputs_and_clips_below_zero() {
        let mut p = SensorProfile {
            name: "t".into(),
            bits: 12,
            black_level: 0.0,
            white_level: 4095.0,
            cfa: Cfa::Rggb,
            colour_matrix: None,
        };
        assert_eq!(apply_matrix(&p, [0.1, 0.2, 0.3]), [0.1, 0.2, 0.3]);
        // Row r gives output channel r: out = (2 R − B, G, B − R).
        p.colour_matrix = Some([[2.0, 0.0, -1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 1.0]]);
        let out = apply_matrix(&p, [0.4, 0.2, 0.1]);
        let want = [0.7, 0.2, 0.0];
        for c in 0..3 {
            assert!((out[c] - want[c]).abs() < 1e-6, "{out:?}");
        }
    }
}
