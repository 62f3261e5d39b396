//! Live coverage: which parts of the probe the sweep has lit so far, as the per-pixel maximum of
//! the probe grids over the captures, so the operator sees where light is still missing.

use crate::base::LinearImage;
use crate::base::{PROBE_LEN, PROBE_RES};
use crate::figure::{draw_text, fill, line_height};
use crate::probe::{in_mask, mask_indices};

/// A probe pixel counts as lit once its brightest capture reached this share of the brightest
/// pixel of all (what `coverage` on the console and the sweep's summary report).
pub const LIT_LEVEL: f32 = 0.25;

/// Side of the ball in the coverage figure (the 64 × 64 grid, each cell 4 × 4 pixels).
const FIGURE_SIDE: u32 = 256;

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

    /// [`Self::lit_fraction`] at [`LIT_LEVEL`].
    pub fn lit_share(&self) -> f64 {
        self.lit_fraction(LIT_LEVEL)
    }

    /// The coverage figure (`coverage.png`): the map enlarged to 256 × 256, then a legend: a grey
    /// ramp from no light to the peak with the lit level marked, the lit share, the count.
    pub fn figure(&self) -> LinearImage {
        let map = self.image();
        let text = line_height(1);
        let legend_h = 4 + 12 + text + 8 + 3 * (text + 4) + 4;
        let mut img = LinearImage::new(FIGURE_SIDE, FIGURE_SIDE + legend_h);
        fill(&mut img, 0, 0, FIGURE_SIDE, FIGURE_SIDE + legend_h, [0.12; 3]);
        let cell = FIGURE_SIDE / PROBE_RES as u32;
        for y in 0..FIGURE_SIDE {
            for x in 0..FIGURE_SIDE {
                img.set(x, y, map.pixel(x / cell, y / cell));
            }
        }
        // The ramp shows what the map's greys mean (the map is linear, encoded as sRGB).
        let y0 = FIGURE_SIDE + 4;
        for x in 0..FIGURE_SIDE {
            let v = x as f32 / (FIGURE_SIDE - 1) as f32;
            for y in y0..y0 + 8 {
                img.set(x, y, [v; 3]);
            }
        }
        let knee = (LIT_LEVEL * (FIGURE_SIDE - 1) as f32) as u32;
        fill(&mut img, knee, y0, 1, 10, [1.0, 0.3, 0.2]);
        let grey = [0.85; 3];
        let mut y = y0 + 12;
        draw_text(&mut img, 0, y, "none", 1, grey);
        draw_text(&mut img, knee.saturating_sub(8), y, "lit", 1, [1.0, 0.3, 0.2]);
        draw_text(&mut img, FIGURE_SIDE - 4 * 8, y, "peak", 1, grey);
        y += text + 8;
        let lines = [
            format!("lit: {:.0}% of the ball", 100.0 * self.lit_share()),
            format!("(best capture >= {:.0}% of peak)", 100.0 * LIT_LEVEL),
            format!("{} captures", self.captures),
        ];
        for l in &lines {
            draw_text(&mut img, 0, y, l, 1, grey);
            y += text + 4;
        }
        img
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_is_the_map_enlarged_over_its_legend() {
        let mut cov = Coverage::default();
        // Half the ball lit (the left half of the grid), the other half at a tenth of the peak.
        let grid: Vec<f32> =
            (0..PROBE_LEN).map(|i| if (i / 3) % PROBE_RES < PROBE_RES / 2 { 1.0 } else { 0.1 }).collect();
        cov.add(&grid);
        let share = cov.lit_share();
        assert!((share - 0.5).abs() < 0.05, "{share}");
        let fig = cov.figure();
        assert_eq!(fig.width, FIGURE_SIDE);
        assert!(fig.height > FIGURE_SIDE + 40, "room for the legend");
        let map = cov.image();
        for (x, y) in [(100u32, 128u32), (200, 128), (2, 2)] {
            assert_eq!(fig.pixel(x, y), map.pixel(x / 4, y / 4), "at {x},{y}");
        }
        // The legend's ramp runs from black to white under the map.
        assert!(fig.pixel(0, FIGURE_SIDE + 6)[0] < 0.01 && fig.pixel(FIGURE_SIDE - 1, FIGURE_SIDE + 6)[0] > 0.99);
        // Its text rows hold lit pixels.
        let text_rows = FIGURE_SIDE + 16..fig.height;
        assert!(text_rows.into_iter().any(|y| (0..FIGURE_SIDE).any(|x| fig.pixel(x, y)[0] > 0.5)));
        // No line runs off the bottom: the last rows are margin.
        let margin = fig.height - 3..fig.height;
        assert!(margin.into_iter().all(|y| (0..FIGURE_SIDE).all(|x| fig.pixel(x, y)[0] < 0.5)), "a line is cut off");
    }
}
