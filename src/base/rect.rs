//! A rectangle in frame pixels: the probe box, the target box, a crop.

/// A rectangle in frame pixels: the columns `x .. x + w` of the rows `y .. y + h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Rect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

/// Text that is not `X,Y,W,H`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot parse box `{text}`: expected X,Y,W,H in pixels")]
pub struct BadRect {
    pub text: String,
}

impl std::fmt::Display for Rect {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{},{}", self.x, self.y, self.w, self.h)
    }
}

impl std::str::FromStr for Rect {
    type Err = BadRect;
    /// `X,Y,W,H` with `W, H > 0`; spaces around the numbers are allowed.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || BadRect { text: s.to_owned() };
        let parts: Vec<u32> =
            s.split(',').map(|p| p.trim().parse::<u32>()).collect::<Result<_, _>>().map_err(|_| bad())?;
        match parts[..] {
            [x, y, w, h] if w > 0 && h > 0 => Ok(Rect { x, y, w, h }),
            _ => Err(bad()),
        }
    }
}

/// Text that is not the ball's box `X,Y,SIZE` (or `X,Y,W,H`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot parse the ball's box `{text}`: expected X,Y,SIZE in pixels (the top-left corner and the side of a square around the ball)")]
pub struct BadSquare {
    pub text: String,
}

impl Rect {
    /// The ball's box: `X,Y,SIZE`, a square (the ball images as a circle), or `X,Y,W,H`.
    pub fn parse_square(s: &str) -> Result<Rect, BadSquare> {
        let bad = || BadSquare { text: s.to_owned() };
        let parts: Vec<u32> =
            s.split(',').map(|p| p.trim().parse::<u32>()).collect::<Result<_, _>>().map_err(|_| bad())?;
        match parts[..] {
            [x, y, size] if size > 0 => Ok(Rect { x, y, w: size, h: size }),
            [x, y, w, h] if w > 0 && h > 0 => Ok(Rect { x, y, w, h }),
            _ => Err(bad()),
        }
    }

    /// Whether the rectangle lies inside a `width × height` frame (computed without overflow).
    pub fn inside(&self, width: u32, height: u32) -> bool {
        u64::from(self.x) + u64::from(self.w) <= u64::from(width)
            && u64::from(self.y) + u64::from(self.h) <= u64::from(height)
    }

    /// Whether `inner` lies inside this rectangle.
    pub fn contains(&self, inner: &Rect) -> bool {
        inner.x >= self.x
            && inner.y >= self.y
            && u64::from(inner.x) + u64::from(inner.w) <= u64::from(self.x) + u64::from(self.w)
            && u64::from(inner.y) + u64::from(inner.h) <= u64::from(self.y) + u64::from(self.h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_what_it_prints_and_refuses_the_rest() {
        let r = Rect { x: 3, y: 4, w: 50, h: 60 };
        assert_eq!(r.to_string().parse::<Rect>(), Ok(r));
        assert_eq!(" 3, 4 ,50,60".parse::<Rect>(), Ok(r));
        for bad in ["", "1,2,3", "1,2,3,4,5", "1,2,0,4", "1,2,3,0", "-1,2,3,4", "a,b,c,d"] {
            assert_eq!(bad.parse::<Rect>(), Err(BadRect { text: bad.to_owned() }), "{bad}");
        }
    }

    #[test]
    fn the_balls_box_is_a_square_by_its_side_or_any_box() {
        assert_eq!(Rect::parse_square("3,4,50"), Ok(Rect { x: 3, y: 4, w: 50, h: 50 }));
        assert_eq!(Rect::parse_square("3,4,50,60"), Ok(Rect { x: 3, y: 4, w: 50, h: 60 }));
        for bad in ["", "1,2", "1,2,0", "1,2,3,0", "1,2,3,4,5", "auto", "-1,2,3"] {
            let e = Rect::parse_square(bad).unwrap_err().to_string();
            assert!(e.contains("X,Y,SIZE"), "{bad}: {e}");
        }
    }

    #[test]
    fn inside_does_not_overflow() {
        let r = Rect { x: u32::MAX, y: 0, w: 2, h: 1 };
        assert!(!r.inside(u32::MAX, 10));
        assert!(Rect { x: 8, y: 6, w: 2, h: 4 }.inside(10, 10));
        assert!(!Rect { x: 8, y: 7, w: 2, h: 4 }.inside(10, 10));
    }
}
