//! The renderer: direct distant light with cast shadows, linear in the illumination.
//!
//! For each pixel the camera ray's first hit is found once, with its shadow mask over the
//! direction set (a shadow ray per direction above the surface, against every object). An image
//! under radiance `L` is then `Σ_k V_k L_k Δω f(...)` per pixel ([`crate::probe::ball::shade`]):
//! exactly linear in `L`, so `render(L1 + L2) = render(L1) + render(L2)`.

use super::scene::{albedo, normal, Scene};
use crate::base::LinearImage;
use crate::probe::ball::{active, shade};
use crate::probe::brdf::{Material, Vec3};
use crate::probe::directions::DirectionSet;

struct PixelHit {
    material: Material,
    n: Vec3,
    v: Vec3,
    /// Visibility bit per direction.
    visible: Vec<u64>,
    is_probe: bool,
}

/// A scene with its hits and shadow masks precomputed.
pub struct Prepared {
    pub width: u32,
    pub height: u32,
    pub set: DirectionSet,
    pixels: Vec<Option<PixelHit>>,
    /// The image under uniform radiance 1, made at the first light with a uniform floor.
    uniform: std::sync::OnceLock<LinearImage>,
}

impl Prepared {
    pub fn new(scene: &Scene, set: DirectionSet) -> Self {
        let (w, h) = (scene.width, scene.height);
        let words = set.len().div_ceil(64);
        let rows: Vec<u32> = (0..h).collect();
        let per_row = |y: u32| -> Vec<Option<PixelHit>> {
            (0..w)
                .map(|x| {
                    let d = scene.ray(x, y);
                    let (i, t) = scene.intersect(scene.eye, d)?;
                    let o = &scene.objects[i];
                    let p = scene.eye + t * d;
                    let n = normal(&o.shape, p);
                    let mut visible = vec![0u64; words];
                    for (k, &dir) in set.dirs.iter().enumerate() {
                        if n.dot(&dir) > 0.0 && !scene.occluded(p, dir, i) {
                            visible[k / 64] |= 1 << (k % 64);
                        }
                    }
                    let material = Material { diffuse: albedo(o, p, n), ..o.material };
                    Some(PixelHit { material, n, v: -d, visible, is_probe: o.is_probe })
                })
                .collect()
        };
        let pixels = parallel_rows(&rows, per_row).into_iter().flatten().collect();
        Prepared { width: w, height: h, set, pixels, uniform: std::sync::OnceLock::new() }
    }

    /// Noise-free linear radiance under `radiance` (one RGB value per direction).
    ///
    /// The image is linear in the light, so a light with a uniform floor `m` (per channel, its
    /// least value over the directions: the sweep's weak ambient light) renders as
    /// `m · render(1) + render(L − m)`: the image under uniform light is made once, and the rest
    /// is a spotlight's patch, a few directions of the set instead of all of them.
    pub fn render(&self, radiance: &[[f32; 3]]) -> LinearImage {
        assert_eq!(radiance.len(), self.set.len());
        let floor = radiance.iter().fold([f32::INFINITY; 3], |m, r| [m[0].min(r[0]), m[1].min(r[1]), m[2].min(r[2])]);
        if !floor.iter().all(|&m| m.is_finite() && m > 0.0) {
            return self.render_direct(radiance);
        }
        let rest: Vec<[f32; 3]> =
            radiance.iter().map(|r| [r[0] - floor[0], r[1] - floor[1], r[2] - floor[2]]).collect();
        let uniform = self.uniform.get_or_init(|| self.render_direct(&vec![[1.0; 3]; self.set.len()]));
        let mut img = self.render_direct(&rest);
        for (px, u) in img.data.chunks_exact_mut(3).zip(uniform.data.chunks_exact(3)) {
            for c in 0..3 {
                px[c] += floor[c] * u[c];
            }
        }
        img
    }

    /// [`Self::render`] direction by direction, over every direction the light reaches (the
    /// reference the split is tested against).
    pub fn render_direct(&self, radiance: &[[f32; 3]]) -> LinearImage {
        let act = active(radiance);
        let rows: Vec<u32> = (0..self.height).collect();
        let per_row = |y: u32| -> Vec<f32> {
            let mut out = vec![0.0f32; self.width as usize * 3];
            for x in 0..self.width as usize {
                if let Some(p) = &self.pixels[y as usize * self.width as usize + x] {
                    let rgb = shade(&p.material, p.n, p.v, &self.set, radiance, &act, |k| {
                        p.visible[k / 64] >> (k % 64) & 1 == 1
                    });
                    for c in 0..3 {
                        out[x * 3 + c] = rgb[c] as f32;
                    }
                }
            }
            out
        };
        let data = parallel_rows(&rows, per_row).into_iter().flatten().collect();
        LinearImage { width: self.width, height: self.height, data }
    }

    /// Bounding box (x, y, w, h) of the probe's pixels, made square.
    pub fn probe_bounds(&self) -> Option<(u32, u32, u32, u32)> {
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for (i, p) in self.pixels.iter().enumerate() {
            if p.as_ref().is_some_and(|p| p.is_probe) {
                let (x, y) = (i as u32 % self.width, i as u32 / self.width);
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            }
        }
        (x0 <= x1).then(|| {
            let side = (x1 - x0 + 1).max(y1 - y0 + 1);
            (x0, y0, side.min(self.width - x0), side.min(self.height - y0))
        })
    }

    /// Whether pixel (x, y) sees direction k.
    #[cfg(test)]
    pub fn sees(&self, x: u32, y: u32, k: usize) -> Option<bool> {
        self.pixels[(y * self.width + x) as usize].as_ref().map(|p| p.visible[k / 64] >> (k % 64) & 1 == 1)
    }
}

/// Maps rows on two threads (the boards and this machine have two or four cores).
fn parallel_rows<T: Send>(rows: &[u32], f: impl Fn(u32) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 4);
    let chunk = rows.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> =
            rows.chunks(chunk).map(|c| s.spawn(|| c.iter().map(|&y| f(y)).collect::<Vec<_>>())).collect();
        handles.into_iter().flat_map(|h| h.join().expect("render thread panicked")).collect()
    })
}
