//! Height fog (ground fog) measured on the pairs of views the fusion fuses: extinction
//! sigma_p e^{-(h - base) / H} at height h along the cameras' up axis, with one airlight
//! (measured with it as [`super::fusion::measure_fog`] measures it).
//!
//! Along a straight path a -> b the optical depth is sigma_p times the path's effective length
//! |b - a| e^{-(h_a - base) / H} (1 - e^{-x}) / x, x = (h_b - h_a) / H: for a fixed H the
//! pairs are a homogeneous problem in that length, so [`measure`] scans H and fits sigma_p at
//! each as [`super::fusion::measure_fog`] does. H = infinity is the homogeneous fog, so the
//! height model is kept only where it explains the pairs better by more than its extra
//! parameter costs. The in-scatter of any such path is A (1 - l) with the one airlight, so
//! the fusion's inversion is unchanged; only each view's l differs.
//!
//! Why a parametric profile and not the fitted `field` medium's grid: the fit fixes the fog and
//! the geometry together, and a 32^3 grid over a street's extent has cells of metres, about the
//! scale height of ground fog; the fused output through the render's transmissions came out
//! below the single-frame oracle on ground fog (16.6 vs 19.5 dB on pixels with depth).

use super::fusion::{
    airlight_and_error, anchor_groups, dist, fit_sigma, joint_cost, relative_std, thinned, AirlightPrior, FogNoise,
    FogPair, MeasuredFog,
};
use crate::data::camera::Pose;
use serde::Serialize;

/// Largest exponent a profile evaluates (e^50): paths that far below the base are opaque.
const MAX_EXPONENT: f64 = 50.0;

/// Where a height fog's extinction is sigma_p and how fast it falls with height.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeightProfile {
    /// Unit up axis (scene coordinates).
    pub up: [f64; 3],
    /// Height along `up` where the extinction is sigma_p (the cameras' mean height).
    pub base: f64,
    /// Scale height H (scene units): the extinction falls by e every H upwards.
    pub scale: f64,
}

/// (1 - e^{-x}) / x, the mean of e^{-s} over s in [0, x]; 1 at 0; x at most
/// [`MAX_EXPONENT`] below 0.
pub fn mean_decay(x: f64) -> f64 {
    let x = x.max(-MAX_EXPONENT);
    if x.abs() < 1e-12 {
        1.0 - 0.5 * x
    } else {
        -(-x).exp_m1() / x
    }
}

impl HeightProfile {
    /// The cameras' mean up axis (their poses' second column) and mean height along it, with
    /// scale height `scale`; None where the up axes cancel.
    pub fn of_poses<'a>(poses: impl IntoIterator<Item = &'a Pose>, scale: f64) -> Option<HeightProfile> {
        let (mut up, mut centre, mut n) = ([0.0f64; 3], [0.0f64; 3], 0.0);
        for p in poses {
            for k in 0..3 {
                up[k] += p[k][1];
                centre[k] += p[k][3];
            }
            n += 1.0;
        }
        let len = up.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(len > 1e-9 && n > 0.0) {
            return None;
        }
        let up = up.map(|v| v / len);
        let base = (0..3).map(|k| up[k] * centre[k] / n).sum();
        Some(HeightProfile { up, base, scale })
    }

    /// Height of `x` above the base.
    pub fn height(&self, x: [f64; 3]) -> f64 {
        (0..3).map(|k| self.up[k] * x[k]).sum::<f64>() - self.base
    }

    /// The effective length of the path a -> b: its optical depth over sigma_p.
    pub fn length(&self, a: [f64; 3], b: [f64; 3]) -> f64 {
        let (ha, hb) = (self.height(a), self.height(b));
        let start = (-ha / self.scale).min(MAX_EXPONENT).exp();
        dist(a, b) * start * mean_decay((hb - ha) / self.scale)
    }
}

/// Scale heights [`measure`] scans, as multiples of the pairs' median height above the base
/// (2^(k/2) for k in -4..=12): from fog a quarter of the scene's height deep to one 64 times it,
/// which is homogeneous to within 1.5% across the scene.
const SCALE_STEPS: std::ops::RangeInclusive<i32> = -4..=12;

/// The height fog (or the homogeneous fog, where a height profile does not explain the pairs
/// better by more than ln of their residual count, the BIC's price of one parameter) that best
/// explains `pairs`, heights along `axis` (its scale is ignored), with the airlight measured
/// with it from the prior `airlight` (standard deviation `airlight_std`), and the
/// noise handling, outlier truncation and standard error of
/// [`super::fusion::measure_fog`] (the error at the chosen scale height); and how much better
/// it explains them than the paths' own transmissions ([`FogPair::transmission`]: the render's,
/// for a medium the fusion cannot integrate) in the same truncated chi-square cost. The search
/// starts from the homogeneous fog those transmissions imply. None with fewer than two anchors
/// of enough pairs or no usable transmission.
pub fn measure(
    pairs: &[FogPair],
    airlight: [f64; 3],
    airlight_std: f64,
    axis: HeightProfile,
    observation: f64,
    misregistration: f64,
) -> Option<MeasuredFog> {
    let pairs = thinned(pairs);
    if anchor_groups(&pairs).len() < 2 {
        return None;
    }
    let mut implied: Vec<f64> = pairs
        .iter()
        .flat_map(|p| (0..2).map(move |k| (p.transmission[k], p.distance[k])))
        .filter(|&(l, d)| l > 0.0 && l < 1.0 && d > 0.0)
        .map(|(l, d)| -l.ln() / d)
        .collect();
    let start = crate::stats::median(&mut implied).filter(|s| *s > 0.0 && s.is_finite())?;
    let all: Vec<&FogPair> = pairs.iter().collect();
    let prior = AirlightPrior { mean: airlight, std: airlight_std };
    let (first, noise) = FogNoise::rescaled(&all, prior, observation, misregistration, start)?;
    let homogeneous = fit_sigma(&all, prior, noise, first, 1.3, 8);
    let homogeneous_cost = joint_cost(&all, prior, noise, homogeneous);
    let mut heights: Vec<f64> = pairs.iter().map(|p| axis.height(p.point).abs()).collect();
    let median_distance = crate::stats::median(&mut pairs.iter().map(|p| p.distance[0]).collect::<Vec<_>>())?;
    let unit = crate::stats::median(&mut heights)?.max(1e-3 * median_distance);
    if !(unit > 0.0 && unit.is_finite()) {
        return None;
    }
    // Pairs whose lengths are the effective lengths at scale height h.
    let at = |h: f64| -> Vec<FogPair> {
        let profile = HeightProfile { scale: h, ..axis };
        pairs
            .iter()
            .map(|p| FogPair { distance: [0, 1].map(|k| profile.length(p.cameras[k], p.point)), ..*p })
            .collect()
    };
    // sigma_p and cost at log scale height `lh`, from sigma near `guess`.
    let fit_at = |lh: f64, guess: Option<f64>| -> (f64, f64) {
        let scaled = at(lh.exp());
        let set: Vec<&FogPair> = scaled.iter().collect();
        let ratio = crate::stats::median(
            &mut pairs.iter().zip(&scaled).map(|(p, s)| p.distance[0] / s.distance[0]).collect::<Vec<_>>(),
        )
        .unwrap_or(1.0);
        let sigma = match guess {
            Some(g) => fit_sigma(&set, prior, noise, g, 1.5, 8),
            None => fit_sigma(&set, prior, noise, homogeneous * ratio, 4.0, 16),
        };
        (sigma, joint_cost(&set, prior, noise, sigma))
    };
    let grid: Vec<(f64, f64, f64)> = SCALE_STEPS
        .map(|k| {
            let lh = (unit * 2f64.powf(f64::from(k) / 2.0)).ln();
            let (s, c) = fit_at(lh, None);
            (lh, s, c)
        })
        .collect();
    let best = (0..grid.len()).min_by(|&a, &b| grid[a].2.total_cmp(&grid[b].2))?;
    // Golden-section search in log H between the best point's neighbours.
    let (mut a, mut b) = (grid[best.saturating_sub(1)].0, grid[(best + 1).min(grid.len() - 1)].0);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let guess = Some(grid[best].1);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (fit_at(x1, guess), fit_at(x2, guess));
    for _ in 0..12 {
        if f1.1 < f2.1 {
            (b, x2, f2) = (x2, x1, f1);
            x1 = b - g * (b - a);
            f1 = fit_at(x1, guess);
        } else {
            (a, x1, f1) = (x1, x2, f2);
            x2 = a + g * (b - a);
            f2 = fit_at(x2, guess);
        }
    }
    let (lh, (sigma_h, cost_h)) = if f1.1 < f2.1 { (x1, f1) } else { (x2, f2) };
    let price = ((all.len() * 3) as f64).ln();
    let (sigma_p, profile, cost) = if homogeneous_cost - cost_h > price {
        (sigma_h, Some(HeightProfile { scale: lh.exp(), ..axis }), cost_h)
    } else {
        (homogeneous, None, homogeneous_cost)
    };
    let fog_pairs = match profile {
        Some(p) => at(p.scale),
        None => pairs.clone(),
    };
    // The paths' own transmissions as lengths at sigma 1.
    let own: Vec<FogPair> = pairs.iter().map(|p| FogPair { distance: p.transmission.map(|l| -l.ln()), ..*p }).collect();
    // With the same freedom of the airlight.
    let own_cost = joint_cost(&own.iter().collect::<Vec<_>>(), prior, noise, 1.0);
    let m = airlight_and_error(&fog_pairs, prior, noise, sigma_p);
    Some(MeasuredFog {
        sigma_p,
        rel_std: relative_std(&fog_pairs, m.airlight, m.airlight_std, noise, sigma_p).hypot(m.sigma_std / sigma_p),
        pairs: pairs.len() * 3,
        profile,
        gain_over_render: Some(own_cost - cost),
        airlight: m.airlight,
        airlight_std: m.airlight_std,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_effective_length_is_the_integral_of_the_profile() {
        let p = HeightProfile { up: [0.0, 1.0, 0.0], base: 1.5, scale: 3.0 };
        for (a, b) in [
            ([0.0, 1.5, 0.0], [0.0, 1.5, -30.0]),
            ([0.0, 1.5, 0.0], [2.0, 0.0, -20.0]),
            ([0.0, 1.5, 0.0], [-1.0, 9.0, -40.0]),
            ([0.0, 1.5, 0.0], [0.0, 1.5 + 1e-9, -5.0]),
        ] {
            let n = 20_000;
            let mid: f64 = (0..n)
                .map(|i| {
                    let t = (i as f64 + 0.5) / n as f64;
                    let x = [0, 1, 2].map(|k| a[k] + t * (b[k] - a[k]));
                    (-p.height(x) / p.scale).exp()
                })
                .sum::<f64>()
                / n as f64
                * dist(a, b);
            let got = p.length(a, b);
            assert!((got / mid - 1.0).abs() < 1e-6, "{a:?} -> {b:?}: {got} vs {mid}");
        }
        assert_eq!(mean_decay(0.0), 1.0);
        assert!(mean_decay(1e3).is_finite() && mean_decay(-1e3).is_finite());
    }
}
