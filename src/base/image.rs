//! The linear RGB image every floor passes around.

/// A linear RGB image, interleaved, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl LinearImage {
    pub fn new(width: u32, height: u32) -> Self {
        LinearImage { width, height, data: vec![0.0; width as usize * height as usize * 3] }
    }

    pub fn pixel(&self, x: u32, y: u32) -> [f32; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    pub fn set(&mut self, x: u32, y: u32, rgb: [f32; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// Copy of the rectangle (x, y, w, h), which must lie inside.
    pub fn crop(&self, x: u32, y: u32, w: u32, h: u32) -> LinearImage {
        let mut out = LinearImage::new(w, h);
        for row in 0..h {
            let src = ((y + row) as usize * self.width as usize + x as usize) * 3;
            let dst = row as usize * w as usize * 3;
            out.data[dst..dst + w as usize * 3].copy_from_slice(&self.data[src..src + w as usize * 3]);
        }
        out
    }
}
