//! Equirectangular (lat-long) environment maps as distant radiance.
//!
//! Convention (Poly Haven / three.js): +Y up, the centre column looks along −Z, `u` grows towards
//! +X. Pixel (u, v) ∈ [0, 1]² is the direction `φ = 2π(u − ½)`, `θ = πv` from +Y:
//! `d = (sin θ sin φ, cos θ, −sin θ cos φ)`. A yaw turns the map about +Y.
//!
//! To put a map on a [`DirectionSet`], each map pixel's radiance, weighted by its solid angle
//! `sin θ Δθ Δφ`, goes to its nearest direction; each direction's radiance is the weighted mean.

use super::directions::DirectionSet;
use crate::base::LinearImage;
use crate::base::Vec3;

/// The two CC0 environment maps built in (Poly Haven, see data/envmaps/SOURCE.md): name and
/// Radiance HDR bytes.
pub const BUILTIN: &[(&str, &[u8])] = &[
    ("venice-sunset", include_bytes!("../../data/envmaps/venice_sunset_1k.hdr")),
    ("royal-esplanade", include_bytes!("../../data/envmaps/royal_esplanade_1k.hdr")),
];

/// A built-in map that does not decode (a damaged build).
#[derive(Debug, thiserror::Error)]
#[error("decoding the built-in environment map {name}: {source}")]
pub struct BuiltinError {
    pub name: String,
    pub source: image::ImageError,
}

/// Decodes a built-in map (`name`, `bytes` from [`BUILTIN`]).
pub fn decode_builtin(name: &str, bytes: &[u8]) -> Result<LinearImage, BuiltinError> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Hdr)
        .map_err(|source| BuiltinError { name: name.to_owned(), source })?
        .to_rgb32f();
    Ok(LinearImage { width: img.width(), height: img.height(), data: img.into_raw() })
}

/// The built-in map called `name`, decoded, or `None` for a name not built in.
pub fn builtin(name: &str) -> Option<Result<LinearImage, BuiltinError>> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(n, bytes)| decode_builtin(n, bytes))
}

/// Direction of map coordinates (u, v), turned by `yaw` radians about +Y.
pub fn direction(u: f64, v: f64, yaw: f64) -> Vec3 {
    let phi = 2.0 * std::f64::consts::PI * (u - 0.5) + yaw;
    let theta = std::f64::consts::PI * v;
    Vec3::new(theta.sin() * phi.sin(), theta.cos(), -theta.sin() * phi.cos())
}

/// Area-downsamples a map by an integer factor (so the projection below stays cheap).
pub fn downsample(img: &LinearImage, factor: u32) -> LinearImage {
    let factor = factor.max(1);
    let (w, h) = ((img.width / factor).max(1), (img.height / factor).max(1));
    let mut out = LinearImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            let mut count = 0.0;
            for sy in y * factor..((y + 1) * factor).min(img.height) {
                for sx in x * factor..((x + 1) * factor).min(img.width) {
                    let p = img.pixel(sx, sy);
                    for c in 0..3 {
                        acc[c] += p[c];
                    }
                    count += 1.0;
                }
            }
            out.set(x, y, acc.map(|a| a / count));
        }
    }
    out
}

/// The map's radiance on the direction set, scaled by `gain`.
pub fn to_directions(map: &LinearImage, set: &DirectionSet, yaw: f64, gain: f64) -> Vec<[f32; 3]> {
    let factor = (map.width / 256).max(1);
    let small = downsample(map, factor);
    let mut sum = vec![[0.0f64; 3]; set.len()];
    let mut weight = vec![0.0f64; set.len()];
    let grid = NearestGrid::new(set);
    for y in 0..small.height {
        let v = (f64::from(y) + 0.5) / f64::from(small.height);
        let w = (std::f64::consts::PI * v).sin();
        for x in 0..small.width {
            let u = (f64::from(x) + 0.5) / f64::from(small.width);
            let k = grid.nearest(set, direction(u, v, yaw));
            let p = small.pixel(x, y);
            for c in 0..3 {
                sum[k][c] += w * f64::from(p[c]);
            }
            weight[k] += w;
        }
    }
    sum.iter()
        .zip(&weight)
        .enumerate()
        .map(|(k, (s, &w))| {
            if w > 0.0 {
                s.map(|x| (gain * x / w) as f32)
            } else {
                // A cell no map pixel fell in: sample the map at the direction itself.
                let d = set.dirs[k];
                let (u, v) = coordinates(d, yaw);
                let px = ((u * f64::from(small.width)) as u32).min(small.width - 1);
                let py = ((v * f64::from(small.height)) as u32).min(small.height - 1);
                small.pixel(px, py).map(|x| (gain * f64::from(x)) as f32)
            }
        })
        .collect()
}

/// Radiance scaled to power `power` (`Σ_k mean_c L_k Δω`), and the gain that took.
pub fn scale_to_power(raw: &[[f32; 3]], set: &DirectionSet, power: f64) -> (Vec<[f32; 3]>, f64) {
    let have: f64 =
        raw.iter().map(|r| r.iter().map(|&x| f64::from(x)).sum::<f64>() / 3.0).sum::<f64>() * set.solid_angle;
    let gain = power / have.max(1e-30);
    (raw.iter().map(|r| r.map(|x| (f64::from(x) * gain) as f32)).collect(), gain)
}

/// Map coordinates of a direction (inverse of [`direction`]).
pub fn coordinates(d: Vec3, yaw: f64) -> (f64, f64) {
    let two_pi = 2.0 * std::f64::consts::PI;
    let phi = d[0].atan2(-d[2]) - yaw;
    let u = (phi / two_pi + 0.5).rem_euclid(1.0);
    let v = d[1].clamp(-1.0, 1.0).acos() / std::f64::consts::PI;
    (u, v)
}

/// A coarse lat-long bucket grid of candidate directions, so nearest look-ups scan a few dozen
/// directions instead of all N.
struct NearestGrid {
    cols: usize,
    rows: usize,
    buckets: Vec<Vec<usize>>,
}

impl NearestGrid {
    fn new(set: &DirectionSet) -> Self {
        let rows = ((set.len() as f64).sqrt() / 2.0).ceil().max(4.0) as usize;
        let cols = 2 * rows;
        let pi = std::f64::consts::PI;
        // Every point of the sphere has a direction within the covering radius (≈ 0.7 spacing);
        // filing each direction in every bucket its cap of 1.5 spacings touches keeps the nearest
        // one among a bucket's candidates.
        let radius = 1.5 * set.solid_angle.sqrt();
        let mut buckets = vec![Vec::new(); rows * cols];
        for (k, &d) in set.dirs.iter().enumerate() {
            let (u, v) = coordinates(d, 0.0);
            let theta = v * pi;
            let y0 = (((theta - radius) / pi * rows as f64).floor().max(0.0)) as usize;
            let y1 = (((theta + radius) / pi * rows as f64).floor() as usize).min(rows - 1);
            for y in y0..=y1 {
                let (ta, tb) = (y as f64 * pi / rows as f64, (y + 1) as f64 * pi / rows as f64);
                // sin is concave on [0, π]: its minimum over the row is at an edge.
                let sin_min = ta.sin().min(tb.sin());
                let half_u = if sin_min <= radius { 0.5 } else { (radius / sin_min).asin() / (2.0 * pi) };
                if half_u >= 0.5 {
                    for x in 0..cols {
                        buckets[y * cols + x].push(k);
                    }
                    continue;
                }
                let x0 = ((u - half_u) * cols as f64).floor() as isize;
                let x1 = ((u + half_u) * cols as f64).floor() as isize;
                for x in x0..=x1 {
                    buckets[y * cols + x.rem_euclid(cols as isize) as usize].push(k);
                }
            }
        }
        NearestGrid { cols, rows, buckets }
    }

    fn nearest(&self, set: &DirectionSet, d: Vec3) -> usize {
        let (u, v) = coordinates(d, 0.0);
        let x = ((u * self.cols as f64) as usize).min(self.cols - 1);
        let y = ((v * self.rows as f64) as usize).min(self.rows - 1);
        let cand = &self.buckets[y * self.cols + x];
        if cand.is_empty() {
            return set.nearest(d);
        }
        let mut best = (cand[0], f64::NEG_INFINITY);
        for &k in cand {
            let c = set.dirs[k].dot(&d);
            if c > best.1 {
                best = (k, c);
            }
        }
        best.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_follow_the_convention_and_invert() {
        let c = direction(0.5, 0.5, 0.0);
        assert!((c[2] + 1.0).abs() < 1e-12, "centre looks along −Z: {c:?}");
        let x = direction(0.75, 0.5, 0.0);
        assert!((x[0] - 1.0).abs() < 1e-12, "u = 0.75 is +X: {x:?}");
        assert!((direction(0.3, 0.0, 0.0)[1] - 1.0).abs() < 1e-12, "top row is +Y");
        for (u, v) in [(0.1, 0.2), (0.6, 0.7), (0.95, 0.5)] {
            let (u2, v2) = coordinates(direction(u, v, 0.4), 0.4);
            assert!((u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9);
        }
    }

    #[test]
    fn grid_lookup_agrees_with_brute_force() {
        let set = DirectionSet::fibonacci(2048);
        let grid = NearestGrid::new(&set);
        for i in 0..3000 {
            let d = direction((i as f64 * 0.618).fract(), (i as f64 * 0.377).fract(), 0.0);
            let (a, b) = (grid.nearest(&set, d), set.nearest(d));
            let (ca, cb) = (set.dirs[a].dot(&d), set.dirs[b].dot(&d));
            assert!((ca - cb).abs() < 1e-12, "direction {d:?}: grid {a} brute {b}");
        }
    }

    #[test]
    fn a_constant_map_gives_constant_radiance() {
        let mut map = LinearImage::new(64, 32);
        map.data.iter_mut().for_each(|x| *x = 0.7);
        let set = DirectionSet::fibonacci(1024);
        for r in to_directions(&map, &set, 0.3, 2.0) {
            assert!((r[0] - 1.4).abs() < 1e-5);
        }
    }
}
