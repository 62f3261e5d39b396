use super::*;
use crate::probe::ball::render_view;
use crate::probe::geometry::{BallView, CameraModel, Circle};

/// The probe the calibrated renderer draws (perspective view of the fitted outline) must be
/// what the scene renderer's camera records for the same ball and light, when nothing else
/// is in the scene to cast shadows.
#[test]
fn the_ball_renderer_sees_the_ball_as_the_camera_does() {
    let mut scene = Scene::named("still-life", 400, 300).unwrap();
    scene.objects.retain(|o| o.is_probe);
    let set = DirectionSet::fibonacci(1024);
    let prepared = Prepared::new(&scene, set.clone());
    let focal = 150.0 / (scene.fov / 2.0).tan();
    let (x, y, w, h) = prepared.probe_bounds().unwrap();
    // The exact outline from the pixels, by the same fit the sessions use.
    let light = set.disc_light(Vec3::new(0.8, 0.35, 0.5), 20f64.to_radians(), [1.0; 3], 1.0);
    let frame = prepared.render(&light);
    let rough = Circle::inscribed(Rect { x, y, w, h });
    let mut lit = LinearImage::new(400, 300);
    for (i, p) in lit.data.chunks_exact_mut(3).enumerate() {
        let hit = prepared.sees(i as u32 % 400, i as u32 / 400, 0).is_some();
        p.copy_from_slice(&[if hit { 0.0 } else { 1.0 }; 3]);
    }
    let outline = crate::probe::outline::fit_outline(&[lit.clone(), lit.clone(), lit], &rough).unwrap();
    let circle = outline.circle;
    let photo = probe::extract_circle(&frame, &circle).unwrap();
    let camera = CameraModel { width: 400, height: 300, focal_px: Some(focal) };
    let cone = crate::probe::outline::fit_cone(&outline.points, &camera).unwrap();
    let view = BallView::with_cone(&circle, &camera, &cone);
    let rendered = render_view(&Material::SNOOKER_BALL, &view, &set, &light);
    let cells = crate::probe::calibrate::fit_cells(&view);
    let (mut err, mut norm) = (0.0, 0.0);
    for &c in &cells {
        for ch in 0..3 {
            err += f64::from(photo[c * 3 + ch] - rendered[c * 3 + ch]).powi(2);
            norm += f64::from(photo[c * 3 + ch]).powi(2);
        }
    }
    assert!(err < 0.03f64.powi(2) * norm, "relative error {}", (err / norm).sqrt());
}
