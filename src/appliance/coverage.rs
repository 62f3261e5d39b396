//! Live coverage: which parts of the probe the sweep has lit so far, as the per-pixel maximum of
//! the probe grids over the captures, so the operator sees where light is still missing.

use crate::image_io::LinearImage;
use crate::probe::{in_mask, mask_indices};
use crate::solver::fixed::{PROBE_LEN, PROBE_RES};

#[derive(Debug, Clone)]
pub struct Coverage {
    max: Vec<f32>,
    pub captures: usize,
}

impl Default for Coverage {
    fn default() -> Self {
        Coverage { max: vec![0.0; PROBE_LEN], captures: 0 }
    }
}

impl Coverage {
    pub fn add(&mut self, grid: &[f32]) {
        for (m, &g) in self.max.iter_mut().zip(grid) {
            *m = m.max(g);
        }
        self.captures += 1;
    }

    /// Share of the probe's pixels whose brightest capture reached `fraction` of the brightest
    /// pixel of all: 1.0 means every part of the ball has seen a highlight.
    pub fn lit_fraction(&self, fraction: f32) -> f64 {
        let lum: Vec<f32> = mask_indices().iter().map(|&i| self.max[i * 3..i * 3 + 3].iter().sum::<f32>()).collect();
        let peak = lum.iter().cloned().fold(0.0, f32::max);
        if peak <= 0.0 {
            return 0.0;
        }
        lum.iter().filter(|&&l| l >= fraction * peak).count() as f64 / lum.len() as f64
    }

    /// The coverage map, normalised so the brightest pixel is white (outside the mask: dark grey).
    pub fn image(&self) -> LinearImage {
        let peak = self.max.iter().cloned().fold(0.0, f32::max).max(1e-12);
        let mut img = LinearImage::new(PROBE_RES as u32, PROBE_RES as u32);
        for y in 0..PROBE_RES {
            for x in 0..PROBE_RES {
                let i = (y * PROBE_RES + x) * 3;
                let rgb = if in_mask(x, y) {
                    [self.max[i] / peak, self.max[i + 1] / peak, self.max[i + 2] / peak]
                } else {
                    [0.02; 3]
                };
                img.set(x as u32, y as u32, rgb);
            }
        }
        img
    }
}
