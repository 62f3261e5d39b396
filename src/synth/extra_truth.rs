//! Truth lights beyond the eight built-in ones (`synth --extra-truth N`), so that a fidelity
//! figure does not hang on a few lights.

use super::sensor::Rng;
use super::{add, patch, wall_direction, NovelLight};
use crate::probe::directions::DirectionSet;
use crate::session::truth::LightSpec;

/// `count` more truth lights, from their own generator (so the captures and the built-in lights
/// stay as they were): even ones `patch-NN`, a wall patch of angular radius 6° to 40° whose colour
/// has each channel 0.6 to 1, plus the ambient light, as the sweep's lights are; odd ones
/// `light-NN`, a distant light towards the walls in front of the scene of spread 0° to 25°, at
/// the captures' median power, as `relight --light` renders it.
pub(crate) fn lights(
    set: &DirectionSet,
    ambient: &[[f32; 3]],
    count: usize,
    seed: u64,
    at_capture_power: impl Fn(Vec<[f32; 3]>) -> (Vec<[f32; 3]>, f64),
) -> Vec<NovelLight> {
    let mut rng = Rng::new(seed.wrapping_add(2000));
    (0..count)
        .map(|i| {
            let centre = wall_direction(&mut rng);
            if i % 2 == 0 {
                let radius = (6.0 + 34.0 * rng.uniform()).to_radians();
                let colour = [0.6 + 0.4 * rng.uniform(), 0.6 + 0.4 * rng.uniform(), 0.6 + 0.4 * rng.uniform()];
                (format!("patch-{i:02}"), add(&patch(set, centre, radius, colour, 1.0), ambient), None, None)
            } else {
                let spec = LightSpec { direction: [centre.x, centre.y, centre.z], spread_deg: 25.0 * rng.uniform() };
                let (l, _) = at_capture_power(set.disc_light(centre, spec.spread_deg.to_radians(), [1.0; 3], 1.0));
                (format!("light-{i:02}"), l, None, Some(spec))
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::{synthesize, SynthOptions};
    use crate::session::truth::TruthLight;

    #[test]
    fn extra_lights_come_after_the_built_in_ones_and_change_nothing_else() {
        let tmp = tempfile::tempdir().unwrap();
        let opts = |extra_truth| SynthOptions {
            scene: "still-life".into(),
            captures: 3,
            width: 120,
            height: 90,
            seed: 4,
            bayer: false,
            ball: crate::probe::calibrate::BallPreset::Snooker,
            rig: Default::default(),
            extra_truth,
        };
        let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
        synthesize(&opts(0), &a, |_, _| {}).unwrap();
        synthesize(&opts(3), &b, |_, _| {}).unwrap();
        let list = |d: &std::path::Path| -> Vec<TruthLight> {
            serde_json::from_slice(&std::fs::read(d.join("truth/lights.json")).unwrap()).unwrap()
        };
        let (la, lb) = (list(&a), list(&b));
        assert_eq!(lb.len(), la.len() + 3);
        let names: Vec<&str> = lb[la.len()..].iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, ["patch-00", "light-01", "patch-02"]);
        assert!(lb[la.len() + 1].light.is_some() && lb[la.len()].light.is_none(), "a distant light says what it is");
        let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
        for f in ["frame_0001.ppm", "frame_0003.ppm"] {
            assert!(read(&a, f) == read(&b, f), "capture {f} changed");
        }
        for l in &la {
            assert!(read(&a, &l.target) == read(&b, &l.target), "built-in light {} changed", l.name);
        }
        let extra: Vec<Vec<u8>> = lb[la.len()..].iter().map(|l| read(&b, &l.probe)).collect();
        assert!(extra[0] != extra[1] && extra[1] != extra[2], "each extra light is its own");
    }
}
