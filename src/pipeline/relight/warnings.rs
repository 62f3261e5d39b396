//! What relighting tells the user about a probe it cannot reproduce well: a probe mostly outside
//! what the captures span, a typed light partly cut to where the captured lights reached, and a
//! probe photo whose highlight the camera clipped.

/// Above this share of a probe outside the captured span
/// ([`Trained::outside_span`](crate::pipeline::relight::Trained::outside_span)) relighting warns that the
/// light was never captured.
pub const OUTSIDE_SPAN_WARNING: f64 = 0.5;

/// Above this share of a typed light left out ([`light_cut`](crate::pipeline::relight::light_cut))
/// relighting says so.
pub const LIGHT_CUT_WARNING: f64 = 0.1;

/// The warnings for a probe whose share `outside` lies outside the captured span (if over
/// [`OUTSIDE_SPAN_WARNING`]) and for a typed light whose share `cut` was left out (if over
/// [`LIGHT_CUT_WARNING`]), joined; `None` if neither.
pub fn probe_warning(outside: f64, cut: f64) -> Option<String> {
    let cut = (cut > LIGHT_CUT_WARNING).then(|| {
        format!(
            "{:.0} % of this light comes from where no captured light reached the ball (below the table, behind a backdrop, or where the sweep never went), and was left out",
            100.0 * cut
        )
    });
    match (span_warning(outside), cut) {
        (Some(a), Some(b)) => Some(format!("{b}; {a}")),
        (a, b) => a.or(b),
    }
}

/// Fewest clipped cells of a probe photo ([`crate::probe::model::CENSOR_LEVEL`]) that relighting
/// warns of.
pub const CLIPPED_PROBE_WARNING: usize = 4;

/// The cells of a probe grid (64 × 64, interleaved RGB) with a channel at or above `level`
/// ([`ProbeSource::clip_level`](crate::pipeline::relight::ProbeSource::clip_level)): where the camera
/// recorded white, a lower bound of the light and not the light.
pub fn clipped_cells(grid: &[f32], level: f32) -> usize {
    grid.chunks_exact(3).filter(|c| c.iter().any(|&v| v >= level)).count()
}

/// The warning for a probe photo with `cells` clipped cells, if at least
/// [`CLIPPED_PROBE_WARNING`]: the highlight hides how bright the light was. The solve takes
/// those cells as lower bounds, which lifts the relit image towards the light, but only the
/// other cells' evidence says by how much.
pub fn clipped_warning(cells: usize) -> Option<String> {
    (cells >= CLIPPED_PROBE_WARNING).then(|| {
        format!(
            "{cells} cells of the probe photo are clipped: the light is brighter than they show, and they were taken as lower bounds, so the relit image may still be too dark; shoot the probe at a shorter exposure, or several (--probe-photo a.png,b.png,… at several exposures)"
        )
    })
}

/// The warning for a probe whose share `outside` lies outside the captured span, if over
/// [`OUTSIDE_SPAN_WARNING`].
pub fn span_warning(outside: f64) -> Option<String> {
    (outside > OUTSIDE_SPAN_WARNING).then(|| {
        format!(
            "{:.0} % of this probe lies outside what the captures span: the light asked for was never captured, expect a poor relight",
            100.0 * outside
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipped_cells_of_a_probe_are_counted_and_warned_of() {
        let level = crate::probe::model::CENSOR_LEVEL;
        let mut grid = vec![0.3f32; crate::base::PROBE_LEN];
        assert_eq!((clipped_cells(&grid, level), clipped_warning(clipped_cells(&grid, level))), (0, None));
        // One channel at white clips a cell; 0.97 does not.
        grid[0] = 1.0;
        grid[4] = crate::probe::model::CENSOR_LEVEL;
        grid[6..9].fill(0.97);
        grid[300..303].fill(1.0);
        assert_eq!(clipped_cells(&grid, level), 3);
        assert_eq!(clipped_cells(&grid, 2.0), 0, "a bracket's merged clip lies higher");
        assert_eq!(clipped_warning(3), None);
        grid[603] = 0.99;
        let w = clipped_warning(clipped_cells(&grid, level)).expect("four cells");
        assert!(w.starts_with("4 cells of the probe photo are clipped"), "{w}");
    }
}
