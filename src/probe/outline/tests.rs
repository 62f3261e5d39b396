use super::*;
use crate::base::Vec3;

fn disc_frames(c: Circle, w: u32, h: u32, count: usize) -> Vec<LinearImage> {
    // A dark disc on a bright, varying background, anti-aliased by 4 × 4 supersampling.
    (0..count)
        .map(|i| {
            let mut img = LinearImage::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let mut cover = 0.0;
                    for s in 0..16 {
                        let px = f64::from(x) + (f64::from(s % 4) + 0.5) / 4.0;
                        let py = f64::from(y) + (f64::from(s / 4) + 0.5) / 4.0;
                        if (px - c.cx).hypot(py - c.cy) <= c.r {
                            cover += 1.0 / 16.0;
                        }
                    }
                    let bg = 0.5 + 0.3 * ((x as f64 * 0.1 + i as f64).sin());
                    let v = (1.0 - cover) * bg + cover * 0.03;
                    img.set(x, y, [v as f32; 3]);
                }
            }
            img
        })
        .collect()
}

/// The outline refitted from a recorded window (tests/fixtures/README.md: the window's
/// mean luminance on top, twice its standard deviation below) of a synthetic still-life
/// sweep at 400 × 300, as the cone of rays from the camera, against the scene's sphere
/// (centre (0.62, 0.2, 0.45), radius 0.2, seen from (0, 0.42, 2.6)): (axis error, radius
/// error) in pixels, or `None` without an outline.
fn recorded_outline_error(fixture: &str) -> Option<(f64, f64)> {
    let path = format!("{}/tests/fixtures/outline/{fixture}", env!("CARGO_MANIFEST_DIR"));
    let img = image::open(path).unwrap().into_luma16();
    let (w, h) = (img.width() as usize, img.height() as usize / 2);
    let values: Vec<f32> = img.as_raw().iter().map(|&v| f32::from(v) / 65535.0).collect();
    let std: Vec<f32> = values[w * h..].iter().map(|v| v / 2.0).collect();
    let win = Window::from_statistics(271, 131, w, h, values[..w * h].to_vec(), &std).unwrap();
    let outline = win.fit(&Circle { cx: 342.5, cy: 202.5, r: 47.5 })?;
    let focal = 490.62789277262107;
    let camera = CameraModel { width: 400, height: 300, focal_px: Some(focal) };
    let cone = sphere_of(&outline, &camera).1.unwrap();
    let to = Vec3::new(0.62, 0.2 - 0.42, 0.45 - 2.6);
    let off_px = cone.axis.dot(&to.normalize()).clamp(-1.0, 1.0).acos() * focal;
    Some((off_px, ((0.2 / to.norm()).asin() - cone.alpha).abs() * focal))
}

#[test]
fn a_gray_balls_outline_is_found_where_its_edge_changes_sign() {
    // Brighter than the backdrop on its lit side, darker than the table on its shaded side:
    // with one sign of edge for the whole outline no outline was found here.
    let (axis, radius) = recorded_outline_error("gray-ball-window.png").expect("an outline");
    assert!(axis < 0.25 && radius < 0.25, "axis {axis:.2} px, radius {radius:.2} px off");
}

#[test]
fn a_black_ball_on_a_checkered_table_is_found_all_round() {
    // Against the board's dark squares the ball's edge is faint and the first strong edge
    // along the ray is the board's: fitted to the arc against the backdrop alone, the
    // sphere was 1.04 px off in its centre and 0.75 px in its radius here.
    let (axis, radius) = recorded_outline_error("texture-ball-window.png").expect("an outline");
    assert!(axis < 0.25 && radius < 0.25, "axis {axis:.2} px, radius {radius:.2} px off");
}

#[test]
fn the_outline_is_found_to_a_tenth_of_a_pixel() {
    let truth = Circle { cx: 61.3, cy: 47.8, r: 21.7 };
    let frames = disc_frames(truth, 120, 100, 4);
    let rough = Circle { cx: 58.0, cy: 50.0, r: 19.0 };
    let Outline { circle: fit, rms, .. } = fit_outline(&frames, &rough).unwrap();
    assert!((fit.cx - truth.cx).abs() < 0.1 && (fit.cy - truth.cy).abs() < 0.1, "{fit:?}");
    assert!((fit.r - truth.r).abs() < 0.15, "{fit:?}");
    assert!(rms < 0.3, "{rms}");
    assert!(fit.iou(&truth) > 0.99);
}

/// Outline points of the sphere seen as the cone (`axis`, `alpha`) by a 640 × 480 camera
/// of focal length 500 px.
fn cone_points(axis: Vec3, alpha: f64, count: usize) -> Vec<(f64, f64)> {
    // An orthonormal frame (u, v) around the axis, by cross products.
    let u = axis.cross(&Vec3::y()).normalize();
    let v = axis.cross(&u);
    (0..count)
        .map(|i| {
            let t = i as f64 / count as f64 * std::f64::consts::TAU;
            let d: Vec3 = alpha.cos() * axis + alpha.sin() * (t.cos() * u + t.sin() * v);
            // Back to pixels: x − W/2 = f d_x / (−d_z), H/2 − y = f d_y / (−d_z).
            (320.0 + 500.0 * d[0] / -d[2], 240.0 - 500.0 * d[1] / -d[2])
        })
        .collect()
}

const CAM: CameraModel = CameraModel { width: 640, height: 480, focal_px: Some(500.0) };

#[test]
fn the_cone_through_a_spheres_outline_is_the_sphere() {
    // Edge rays of a sphere seen off axis: the cone fit gives back its centre and radius.
    let axis = Vec3::new(0.35, -0.2, -1.0).normalize();
    let alpha = 0.08f64;
    let points = cone_points(axis, alpha, 90);
    let cone = fit_cone(&points, &CAM).unwrap();
    assert!(cone.axis.dot(&axis) > 1.0 - 1e-10, "{cone:?}");
    assert!((cone.alpha - alpha).abs() < 1e-9, "{cone:?}");
    assert_eq!(fit_cone(&points, &CameraModel { focal_px: None, ..CAM }), None);
}

/// The points pushed outwards (from their mean) by `push` pixels where they lie within 40°
/// of straight down in the image, as a contact shadow pushes the edge found.
fn with_contact(points: &[(f64, f64)], push: f64) -> Vec<(f64, f64)> {
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    points
        .iter()
        .map(|&(x, y)| {
            let (dx, dy) = (x - mx, y - my);
            let len = dx.hypot(dy);
            if dy / len > 40f64.to_radians().cos() {
                (x + push * dx / len, y + push * dy / len)
            } else {
                (x, y)
            }
        })
        .collect()
}

#[test]
fn the_arc_where_the_ball_meets_its_support_is_left_out_of_the_sphere() {
    // Far off axis the outline is an ellipse whose long axis ends lie 2 px outside any
    // circle: the exact cone model keeps every point of a clean outline.
    let axis = Vec3::new(0.5, -0.3, -1.0).normalize();
    let alpha = 0.1f64;
    let clean = cone_points(axis, alpha, 180);
    let outline = |points: Vec<(f64, f64)>| {
        let circle = kasa(&points).unwrap();
        Outline { circle, rms: 0.0, points }
    };
    let (_, cone) = sphere_of(&outline(clean.clone()), &CAM);
    let cone = cone.unwrap();
    assert!(cone.axis.dot(&axis) > 1.0 - 1e-10 && (cone.alpha - alpha).abs() < 1e-9, "{cone:?}");
    // With the bottom 80° pushed out by 1.5 px the plain fit moves by about a pixel; the
    // sphere without the contact arc stays within a twentieth of one.
    let pushed = with_contact(&clean, 1.5);
    let angle_px = |c: &Cone| c.axis.dot(&axis).clamp(-1.0, 1.0).acos() * 500.0;
    let plain = fit_cone(&pushed, &CAM).unwrap();
    assert!(angle_px(&plain) > 0.4, "the contact moves the plain fit by {} px", angle_px(&plain));
    let (_, cone) = sphere_of(&outline(pushed), &CAM);
    let cone = cone.unwrap();
    assert!(angle_px(&cone) < 0.05, "{} px", angle_px(&cone));
    assert!((cone.alpha - alpha).abs() * 500.0 < 0.05, "{cone:?}");
    // Without a focal length the circle is the model: a circle's outline with its contact.
    let truth = Circle { cx: 200.0, cy: 150.0, r: 40.0 };
    let ring: Vec<(f64, f64)> = (0..180)
        .map(|i| {
            let t = i as f64 / 180.0 * std::f64::consts::TAU;
            (truth.cx + truth.r * t.cos(), truth.cy + truth.r * t.sin())
        })
        .collect();
    let pushed = with_contact(&ring, 1.5);
    let plain = kasa(&pushed).unwrap();
    assert!((plain.cy - truth.cy).abs() > 0.4, "{plain:?}");
    let ortho = CameraModel { focal_px: None, ..CAM };
    let (circle, none) = sphere_of(&outline(pushed), &ortho);
    assert!(none.is_none());
    assert!(
        (circle.cx - truth.cx).hypot(circle.cy - truth.cy) < 0.05 && (circle.r - truth.r).abs() < 0.05,
        "{circle:?}"
    );
}

#[test]
fn a_flat_window_has_no_outline() {
    let frames: Vec<LinearImage> = (0..3)
        .map(|_| {
            let mut f = LinearImage::new(80, 80);
            f.data.iter_mut().for_each(|x| *x = 0.4);
            f
        })
        .collect();
    assert_eq!(fit_outline(&frames, &Circle { cx: 40.0, cy: 40.0, r: 15.0 }), None);
}
