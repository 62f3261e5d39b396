//! Scenes: spheres and planes seen by a fixed pinhole camera looking along −Z (world = camera
//! axes, +Y up), with the probe ball beside the target objects.

use crate::probe::brdf::{Material, Specular, Vec3};

/// Albedo pattern on a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Texture {
    Plain,
    /// Checkerboard of the given period (metres) between the albedo and `other`.
    Checker {
        period: f64,
        other: [f64; 3],
    },
    /// Stripes along a sphere's latitude, `count` per half turn.
    Stripes {
        count: f64,
        other: [f64; 3],
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Sphere {
        centre: Vec3,
        radius: f64,
    },
    /// Points p with n·p = offset, facing along n.
    Plane {
        normal: Vec3,
        offset: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    pub shape: Shape,
    pub material: Material,
    pub texture: Texture,
    pub is_probe: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub name: &'static str,
    pub width: u32,
    pub height: u32,
    pub eye: Vec3,
    /// Vertical field of view, radians.
    pub fov: f64,
    pub objects: Vec<Object>,
}

/// Names of the built-in scenes.
pub const SCENES: &[&str] = &["still-life", "cutlery", "texture"];

const EPS: f64 = 1e-6;

fn diffuse(rgb: [f64; 3]) -> Material {
    Material { diffuse: rgb, specular: Specular::None, exponent: 1.0 }
}

fn object(shape: Shape, material: Material) -> Object {
    Object { shape, material, texture: Texture::Plain, is_probe: false }
}

fn sphere(c: Vec3, r: f64, m: Material) -> Object {
    object(Shape::Sphere { centre: c, radius: r }, m)
}

impl Scene {
    /// A built-in scene by name.
    pub fn named(name: &str, width: u32, height: u32) -> Option<Scene> {
        let floor = |m: Material| object(Shape::Plane { normal: Vec3::new(0.0, 1.0, 0.0), offset: 0.0 }, m);
        let backdrop =
            object(Shape::Plane { normal: Vec3::new(0.0, 0.0, 1.0), offset: -1.3 }, diffuse([0.75, 0.75, 0.72]));
        let probe = Object {
            shape: Shape::Sphere { centre: Vec3::new(0.62, 0.2, 0.45), radius: 0.2 },
            material: Material::SNOOKER_BALL,
            texture: Texture::Plain,
            is_probe: true,
        };
        let (name, mut objects): (&'static str, Vec<Object>) = match name {
            "still-life" => (
                "still-life",
                vec![
                    floor(diffuse([0.45, 0.42, 0.38])),
                    sphere(Vec3::new(-0.6, 0.26, -0.25), 0.26, diffuse([0.7, 0.12, 0.08])),
                    sphere(
                        Vec3::new(-0.05, 0.22, 0.05),
                        0.22,
                        Material {
                            diffuse: [0.08, 0.18, 0.55],
                            specular: Specular::Dielectric { ior: 1.5 },
                            exponent: 80.0,
                        },
                    ),
                    sphere(
                        Vec3::new(0.25, 0.17, -0.45),
                        0.17,
                        Material {
                            diffuse: [0.0; 3],
                            specular: Specular::Metal { f0: [1.0, 0.78, 0.34] },
                            exponent: 200.0,
                        },
                    ),
                    sphere(Vec3::new(-0.3, 0.08, 0.3), 0.08, diffuse([0.85, 0.85, 0.8])),
                ],
            ),
            "cutlery" => {
                let chrome = Material {
                    diffuse: [0.0; 3],
                    specular: Specular::Metal { f0: [0.92, 0.92, 0.9] },
                    exponent: 3000.0,
                };
                let mut v = vec![floor(diffuse([0.25, 0.16, 0.1]))];
                for i in 0..7 {
                    let x = -0.85 + 0.18 * i as f64;
                    v.push(sphere(Vec3::new(x, 0.07, -0.1 + 0.05 * (i % 2) as f64), 0.07, chrome));
                }
                v.push(sphere(Vec3::new(-0.3, 0.2, -0.5), 0.2, chrome));
                (("cutlery"), v)
            }
            "texture" => {
                let mut f = floor(diffuse([0.8, 0.8, 0.75]));
                f.texture = Texture::Checker { period: 0.04, other: [0.1, 0.1, 0.12] };
                let mut s = sphere(Vec3::new(-0.35, 0.3, -0.2), 0.3, diffuse([0.85, 0.7, 0.2]));
                s.texture = Texture::Stripes { count: 24.0, other: [0.1, 0.25, 0.6] };
                ("texture", vec![f, s, sphere(Vec3::new(0.2, 0.12, 0.1), 0.12, diffuse([0.2, 0.6, 0.25]))])
            }
            _ => return None,
        };
        objects.push(backdrop);
        objects.push(probe);
        Some(Scene { name, width, height, eye: Vec3::new(0.0, 0.42, 2.6), fov: 34f64.to_radians(), objects })
    }

    /// Replaces the probe ball's material.
    pub fn set_probe_material(&mut self, m: Material) {
        self.objects.iter_mut().filter(|o| o.is_probe).for_each(|o| o.material = m);
    }

    /// The camera ray through the centre of pixel (x, y).
    pub fn ray(&self, x: u32, y: u32) -> Vec3 {
        let f = (f64::from(self.height) / 2.0) / (self.fov / 2.0).tan();
        let u = f64::from(x) + 0.5 - f64::from(self.width) / 2.0;
        let v = f64::from(self.height) / 2.0 - (f64::from(y) + 0.5);
        Vec3::new(u, v, -f).normalize()
    }

    /// Nearest hit along `origin + t d`, t > EPS: (object index, t).
    pub fn intersect(&self, origin: Vec3, d: Vec3) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (i, o) in self.objects.iter().enumerate() {
            if let Some(t) = hit(&o.shape, origin, d) {
                if best.is_none_or(|(_, bt)| t < bt) {
                    best = Some((i, t));
                }
            }
        }
        best
    }

    /// Whether anything blocks the direction `d` from `p`.
    pub fn occluded(&self, p: Vec3, d: Vec3, skip: usize) -> bool {
        self.objects.iter().enumerate().any(|(i, o)| i != skip && hit(&o.shape, p, d).is_some())
    }
}

fn hit(shape: &Shape, o: Vec3, d: Vec3) -> Option<f64> {
    match *shape {
        Shape::Sphere { centre, radius } => {
            let oc = o - centre;
            let b = oc.dot(&d);
            let c = oc.dot(&oc) - radius * radius;
            let disc = b * b - c;
            if disc < 0.0 {
                return None;
            }
            let s = disc.sqrt();
            [-b - s, -b + s].into_iter().find(|&t| t > EPS)
        }
        Shape::Plane { normal, offset } => {
            let den = normal.dot(&d);
            if den.abs() < 1e-12 {
                return None;
            }
            let t = (offset - normal.dot(&o)) / den;
            (t > EPS).then_some(t)
        }
    }
}

/// Unit normal of `shape` at `p`.
pub fn normal(shape: &Shape, p: Vec3) -> Vec3 {
    match *shape {
        Shape::Sphere { centre, .. } => (p - centre).normalize(),
        Shape::Plane { normal, .. } => normal,
    }
}

/// Albedo at `p`, texture applied.
pub fn albedo(o: &Object, p: Vec3, n: Vec3) -> [f64; 3] {
    match o.texture {
        Texture::Plain => o.material.diffuse,
        Texture::Checker { period, other } => {
            let cell = (p[0] / period).floor() as i64 + (p[2] / period).floor() as i64;
            if cell.rem_euclid(2) == 0 {
                o.material.diffuse
            } else {
                other
            }
        }
        Texture::Stripes { count, other } => {
            let lat = n[1].clamp(-1.0, 1.0).acos() / std::f64::consts::PI;
            if ((lat * count).floor() as i64).rem_euclid(2) == 0 {
                o.material.diffuse
            } else {
                other
            }
        }
    }
}
