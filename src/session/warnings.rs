//! What relighting tells the user about a probe it cannot reproduce well: a probe mostly outside
//! what the captures span, and a typed light partly cut to where the captured lights reached.

/// Above this share of a probe outside the captured span
/// ([`Trained::outside_span`](super::relight::Trained::outside_span)) relighting warns that the
/// light was never captured.
pub const OUTSIDE_SPAN_WARNING: f64 = 0.5;

/// Above this share of a typed light left out ([`light_cut`](super::relight::light_cut))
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
