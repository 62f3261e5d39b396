//! Tests of [`super`].

use super::*;

fn small_scene() -> (Scene, Prepared) {
    let scene = Scene::named("still-life", 64, 48).unwrap();
    let prepared = Prepared::new(&scene, DirectionSet::fibonacci(1024));
    (scene, prepared)
}

#[test]
fn rendering_is_linear_in_the_light() {
    let (_, p) = small_scene();
    let a = patch(&p.set, Vec3::new(0.2, 0.6, 0.7), 0.6, [1.0, 0.5, 0.2], 1.0);
    let b = patch(&p.set, Vec3::new(-0.5, 0.3, 0.8), 0.4, [0.2, 0.4, 1.0], 2.0);
    let (ra, rb, rab) = (p.render(&a), p.render(&b), p.render(&add(&a, &b)));
    for i in 0..rab.data.len() {
        let want = ra.data[i] + rb.data[i];
        assert!((rab.data[i] - want).abs() <= 1e-5 * (1.0 + want.abs()), "pixel {i}");
    }
    assert!(rab.data.iter().any(|&x| x > 0.01));
}

#[test]
fn a_light_with_a_floor_renders_as_its_floor_plus_the_rest() {
    // The split (m · render(1) + render(L − m)) against the light rendered direction by
    // direction, over all 1024 directions.
    let (_, p) = small_scene();
    let spot = patch(&p.set, Vec3::new(0.2, 0.6, 0.7), 0.3, [1.0, 0.5, 0.2], 1.0);
    let floor = [0.01f32, 0.02, 0.03];
    let lit: Vec<[f32; 3]> = spot.iter().map(|r| [r[0] + floor[0], r[1] + floor[1], r[2] + floor[2]]).collect();
    let (split, direct) = (p.render(&lit), p.render_direct(&lit));
    for i in 0..direct.data.len() {
        let want = direct.data[i];
        assert!((split.data[i] - want).abs() <= 1e-5 * (1.0 + want.abs()), "value {i}: {} vs {want}", split.data[i]);
    }
    // The floor carries light of its own, and the patch more.
    let floor_only = p.render_direct(&vec![floor; p.set.len()]);
    assert!(
        floor_only.data.iter().any(|&x| x > 0.001)
            && direct.data.iter().zip(&floor_only.data).any(|(a, b)| a - b > 0.01)
    );
}

#[test]
fn white_furnace_on_a_white_diffuse_object_gives_its_albedo() {
    // A lone white diffuse sphere under uniform radiance 1: outgoing radiance = albedo.
    let mut scene = Scene::named("still-life", 40, 30).unwrap();
    scene.objects = vec![scene::Object {
        shape: scene::Shape::Sphere { centre: Vec3::new(0.0, 0.42, 0.0), radius: 0.6 },
        material: crate::probe::brdf::Material {
            diffuse: [0.8, 0.8, 0.8],
            specular: crate::probe::brdf::Specular::None,
            exponent: 1.0,
        },
        texture: scene::Texture::Plain,
        is_probe: false,
    }];
    let p = Prepared::new(&scene, DirectionSet::fibonacci(4096));
    let img = p.render(&vec![[1.0; 3]; 4096]);
    let centre = img.pixel(20, 15);
    assert!((centre[0] - 0.8).abs() < 0.01, "{centre:?}");
}

#[test]
fn a_blocker_casts_a_shadow() {
    // The floor right under the red sphere cannot see straight up; the open floor can.
    let (scene, p) = small_scene();
    let up = p.set.nearest(Vec3::y());
    let mut shadowed = 0;
    let mut lit = 0;
    for y in 0..p.height {
        for x in 0..p.width {
            let d = scene.ray(x, y);
            if let Some((i, t)) = scene.intersect(scene.eye, d) {
                let pt = scene.eye + t * d;
                if i == 0 && (pt[0] + 0.6).abs() < 0.1 && (pt[2] + 0.25).abs() < 0.1 {
                    assert_eq!(p.sees(x, y, up), Some(false), "floor under the sphere at {pt:?}");
                    shadowed += 1;
                }
                if i == 0 && pt[0] > -0.1 && pt[0] < 0.3 && pt[2] > 0.75 {
                    assert_eq!(p.sees(x, y, up), Some(true), "open floor at {pt:?}");
                    lit += 1;
                }
            }
        }
    }
    assert!(shadowed > 0 && lit > 0, "shadowed {shadowed}, lit {lit}");
}
