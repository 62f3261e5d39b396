//! What `train` prints of the learnt ball and of the route typed lights take.

use probelight::pipeline::calib::SessionCalibration;
use probelight::pipeline::typed_route::TypedRoute;

/// The learnt ball's misfit and the typed lights' route with the scores it was chosen by.
pub(super) fn print_route(cal: &SessionCalibration, seconds: f64) {
    if let Some(b) = &cal.learnt {
        println!(
            "the ball's reflectance learnt from its captures (a shading curve in n·l and an albedo map): misses {:.1} % of its probes (RMS)",
            100.0 * b.misfit.sqrt()
        );
    }
    let Some(choice) = &cal.typed_route else { return };
    let scores: Vec<String> = [TypedRoute::Model, TypedRoute::Learnt, TypedRoute::Captured]
        .into_iter()
        .filter_map(|r| {
            choice.best_of(r).map(|s| format!("{} {:.2} dB at η {:.0e}", s.route.describe(), s.psnr, s.eta))
        })
        .collect();
    println!(
        "--light takes {} at η = {:.2e} σ₁² (each of {} captures relit from the others' at its estimated light: {}; {seconds:.2} s)",
        cal.route().describe(),
        cal.route_eta().unwrap_or(choice.eta),
        choice.held_out,
        scores.join(", ")
    );
}
