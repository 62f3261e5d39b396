//! RTI light files (`.lp`), the one reader and writer: the count of lights on the first line,
//! then `filename x y z` per light (a unit direction, camera space: +X right, +Y up, +Z towards
//! the camera). RTIBuilder, RelightLab and the PTM fitters read and write this form.

use crate::base::Vec3;

/// What is wrong with a light file, by line (1-based, counting every line of the file).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LpError {
    #[error("empty: an .lp file starts with the number of lights")]
    Empty,
    #[error("line 1: `{text}` is not the number of lights")]
    Count { text: String },
    #[error("line {line}: want `filename x y z`, got `{text}`")]
    Line { line: usize, text: String },
    #[error("line {line}: `{text}` is not a number")]
    Number { line: usize, text: String },
    #[error("line {line}: the direction {direction:?} has no length")]
    NoLength { line: usize, direction: [f64; 3] },
    #[error("says {says} lights but lists {lists}")]
    Mismatch { says: usize, lists: usize },
}

/// Parses a light file. Blank lines and `#` comments are skipped; directions are normalised.
pub fn parse(text: &str) -> Result<Vec<(String, Vec3)>, LpError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (_, first) = lines.next().ok_or(LpError::Empty)?;
    let count: usize = first.trim().parse().map_err(|_| LpError::Count { text: first.trim().to_owned() })?;
    let mut out = Vec::with_capacity(count.min(1 << 16));
    for (no, line) in lines {
        let line_no = no + 1;
        let parts: Vec<&str> = line.split_whitespace().collect();
        let (name, xyz) = match parts.as_slice() {
            [name, x, y, z] => (*name, [*x, *y, *z]),
            _ => return Err(LpError::Line { line: line_no, text: line.trim().to_owned() }),
        };
        let mut d = Vec3::zeros();
        for (v, s) in d.iter_mut().zip(xyz) {
            *v = s.parse().map_err(|_| LpError::Number { line: line_no, text: s.to_owned() })?;
        }
        let len = d.norm();
        if !(len.is_finite() && len > 0.0) {
            return Err(LpError::NoLength { line: line_no, direction: [d.x, d.y, d.z] });
        }
        out.push((name.to_owned(), d.normalize()));
    }
    if out.len() != count {
        return Err(LpError::Mismatch { says: count, lists: out.len() });
    }
    Ok(out)
}

/// The light file listing `lights` (name and direction), in order.
pub fn format<'a>(lights: impl ExactSizeIterator<Item = (&'a str, Vec3)>) -> String {
    let mut text = format!("{}\n", lights.len());
    for (name, d) in lights {
        text.push_str(&format!("{name} {:.6} {:.6} {:.6}\n", d.x, d.y, d.z));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_files_round_trip_and_bad_ones_say_which_line() {
        let lights = [("a.jpg", Vec3::y()), ("sub/b.jpg", Vec3::new(0.6, 0.0, 0.8))];
        let text = format(lights.iter().map(|(n, d)| (*n, *d)));
        assert_eq!(text, "2\na.jpg 0.000000 1.000000 0.000000\nsub/b.jpg 0.600000 0.000000 0.800000\n");
        let back = parse(&text).unwrap();
        for ((n, d), (m, e)) in back.iter().zip(&lights) {
            assert_eq!(n, m);
            assert!((d - e).norm() < 1e-9);
        }
        let ok = parse("2\n# comment\nframe_0001.ppm 0 0 2\n\nsub/frame_0002.ppm 0.6 0 0.8\n").unwrap();
        assert_eq!(ok[0], ("frame_0001.ppm".to_owned(), Vec3::z()));
        for (text, want) in [
            ("", LpError::Empty),
            ("two\n", LpError::Count { text: "two".into() }),
            ("2\na.ppm 0 0 1\n", LpError::Mismatch { says: 2, lists: 1 }),
            ("1\na.ppm 0 0\n", LpError::Line { line: 2, text: "a.ppm 0 0".into() }),
            ("1\na.ppm 0 x 1\n", LpError::Number { line: 2, text: "x".into() }),
            ("1\na.ppm 0 0 0\n", LpError::NoLength { line: 2, direction: [0.0; 3] }),
        ] {
            assert_eq!(parse(text), Err(want), "{text:?}");
        }
        assert!(matches!(parse("1\na.ppm nan 0 1\n"), Err(LpError::NoLength { line: 2, .. })));
    }
}
