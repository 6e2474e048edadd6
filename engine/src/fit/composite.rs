//! Which compositing space a clip's fog was mixed in, decided from the data: the model that
//! better explains how a surface's colour changes with its distance across views. For every
//! surface point two training frames see from different distances (`run::view_pairs`), the
//! Koschmieder model in each candidate space, with that space's own airlight and multi-view
//! sigma_p, predicts the nearer view's colour from the farther one's,
//! C_i = A + (C_j - A) exp(-sigma (D_i - D_j)), in the input encoding (the same units for
//! both). Where the two predictions differ, the one nearer the observation votes; the space
//! with clearly more votes wins. When the votes are few or split (within [`MARGIN`]), or there
//! is no depth to see it with, linear: the physical model for camera data (fog attenuates
//! radiance, and a camera's tone curve is close to the sRGB one that decoding undoes).

use super::run::{composited, view_pairs, Priors};
use crate::data::color::ColorSpace;
use crate::data::scene::Scene;

/// A space wins with more than (1 + MARGIN) / 2 of the votes.
pub const MARGIN: f64 = 0.05;

/// The decision and what it rests on.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The space to fit in.
    pub space: ColorSpace,
    /// Colours better predicted by the linear and by the display model, where they disagree.
    pub votes: [usize; 2],
    /// Why, in words.
    pub reason: String,
}

/// Two predictions closer than this (input encoding) do not vote: there the models agree.
const DISAGREE: f64 = 0.01;
/// Votes needed to decide.
const MIN_VOTES: usize = 200;

/// Per space, its model's prediction of pair colours: airlight, sigma_p, how values encode.
struct Model {
    space: ColorSpace,
    airlight: [f64; 3],
    sigma: f64,
}

impl Model {
    fn of(scene: &Scene, space: ColorSpace) -> Option<(Model, f64)> {
        let p = Priors::of(scene, space);
        Some((Model { space, airlight: p.airlight, sigma: p.sigma_multiview? }, p.norm.radius))
    }

    /// The nearer view's colour (input encoding) predicted from the farther one's.
    fn predict(&self, p: &super::run::ViewPair, c: usize) -> f64 {
        let a = self.airlight[c];
        self.space.encode(a + (composited(p.fj, p.j, c, self.space) - a) * (-self.sigma * (p.d_i - p.d_j)).exp())
    }
}

/// Decides the compositing space of `scene`'s fog from its training frames with depth: where
/// the two models' predictions of a pair's nearer colour differ by more than [`DISAGREE`], the
/// one closer to the observation gets a vote; the space with more than (1 + [`MARGIN`]) / 2 of
/// at least [`MIN_VOTES`] votes wins.
pub fn decide(scene: &Scene) -> Decision {
    let (Some((linear, radius)), Some((display, _))) =
        (Model::of(scene, ColorSpace::Linear), Model::of(scene, ColorSpace::Display))
    else {
        let why = "no multi-view estimate (no depth or parallax) to tell: linear, the physical model";
        return Decision { space: ColorSpace::Linear, votes: [0, 0], reason: format!("auto: {why}") };
    };
    let mut votes = [0usize; 2];
    view_pairs(scene, radius, &mut |p| {
        for c in 0..3 {
            let (l, d) = (linear.predict(p, c), display.predict(p, c));
            if (l - d).abs() > DISAGREE {
                let observed = f64::from(p.fi.image.data[p.i * 3 + c]);
                votes[usize::from((d - observed).abs() < (l - observed).abs())] += 1;
            }
        }
    });
    let n = votes[0] + votes[1];
    let share = |k: usize| votes[k] as f64 / n.max(1) as f64;
    let win = 0.5 * (1.0 + MARGIN);
    let (space, why) = if n < MIN_VOTES {
        (ColorSpace::Linear, format!("the two models disagree on only {n} colours: linear, the physical model"))
    } else if share(1) > win {
        (ColorSpace::Display, format!("display values explain the colour change with distance better ({} of {n} colours where the models disagree)", votes[1]))
    } else if share(0) > win {
        (ColorSpace::Linear, format!("linear radiance explains the colour change with distance better ({} of {n} colours where the models disagree)", votes[0]))
    } else {
        (ColorSpace::Linear, format!("both explain the colour change with distance alike ({} linear, {} display of {n} colours): linear, the physical model", votes[0], votes[1]))
    };
    Decision { space, votes, reason: format!("auto: {why}") }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::{add_sensor_noise, generate, DepthCondition, FogModel, SyntheticConfig};

    /// The thresholds were set on the first group (densities 0.015 / 0.04 / 0.08, the default
    /// street); the second group was run after, unseen: other densities, frame sizes and frame
    /// counts, stereo-like depth, and ground fog. Votes won: 58-86%.
    #[test]
    fn the_space_the_fog_was_mixed_in_is_found_from_the_data() {
        let mut wrong = Vec::new();
        let mut undecided = 0;
        let mut cells = 0;
        let first = [0.015, 0.04, 0.08]
            .map(|s| (s, [(1u64, DepthCondition::Exact), (2, DepthCondition::Stereo), (3, DepthCondition::Exact)]));
        let unseen = [0.02, 0.06, 0.12]
            .map(|s| (s, [(7u64, DepthCondition::Exact), (8, DepthCondition::Stereo), (9, DepthCondition::Stereo)]));
        for (sigma, runs) in first.into_iter().chain(unseen) {
            for space in [ColorSpace::Linear, ColorSpace::Display] {
                for (seed, depth) in runs {
                    let fog = if seed == 9 {
                        FogModel::Height { sigma_p: 2.0 * sigma, height_scale: 3.0 }
                    } else {
                        FogModel::Homogeneous { sigma_p: sigma }
                    };
                    let (width, frames) = if seed >= 7 { (96 + 16 * seed as u32, 10 + seed as u32) } else { (128, 12) };
                    let height = if seed >= 7 { 64 } else { 80 };
                    let cfg =
                        SyntheticConfig { fog, seed, color_space: space, width, height, frames, ..Default::default() };
                    let mut scene = generate(&cfg);
                    depth.apply(&mut scene, seed);
                    add_sensor_noise(&mut scene, 0.01, seed);
                    let d = decide(&scene);
                    eprintln!("sigma {sigma} {space:?} seed {seed} {}: {:?} ({})", depth.name(), d.space, d.reason);
                    cells += 1;
                    if d.reason.contains("alike") || d.reason.contains("only") {
                        undecided += 1;
                    } else if d.space != space {
                        wrong.push((sigma, space, seed));
                    }
                }
            }
        }
        assert!(wrong.is_empty(), "decided the wrong space: {wrong:?}");
        assert!(undecided * 3 <= cells, "{undecided} of {cells} undecided");
        // Without depth there is nothing to decide with.
        let mut scene = generate(&SyntheticConfig::default());
        DepthCondition::None.apply(&mut scene, 1);
        let d = decide(&scene);
        assert_eq!((d.space, d.votes), (ColorSpace::Linear, [0, 0]), "{}", d.reason);
    }
}
