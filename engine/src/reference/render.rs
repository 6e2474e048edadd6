//! f64 reference of the ScatterNeRF renderer and its five losses (METHOD.md, Eq. 10-25), with
//! analytic gradients. The executable spec of the `render_loss` kernel.
//!
//! A ray is a list of segments `[t_i, t_i + delta_i)` (metric lengths) carrying the clear
//! scene (`sigma_c`, `c_c`) and the medium (`sigma_p`, `c_p`), then a tail to `t_far + length`
//! (length may be infinite) holding only medium, then a background colour (the sky).
//! Empty space that the sampler skipped is a segment with `sigma_c = 0`: the medium is then
//! integrated exactly across it, at no cost in network evaluations.
//!
//! Foggy colour (Eq. 10-14), with sigma_F = sigma_c + sigma_p and
//! phi(sigma, delta) = (1 - e^{-sigma delta}) / sigma (-> delta as sigma -> 0, never 0/0):
//!   C_F = sum_i T_i phi_i (sigma_c c_c + sigma_p c_p)_i + T_N [(1 - T_tail) c_tail + T_tail c_bg]
//!   T_i = exp(-sum_{j<i} sigma_F,j delta_j),  T_tail = exp(-sigma_tail * length)
//! Clear colour (Eq. 16-18): the same with sigma_p = 0, c_bg behind; weights w_c,i.
//! Depth (Eq. 24): D = sum_i w_c,i (t_i + delta_i / 2), unnormalised as in the paper.
//! Transmission (Koschmieder's l): the medium's transmittance to where the clear light comes
//! from, l = sum_i w_c,i exp(-sum_{j<i} sigma_p,j delta_j) + T_c,N * T_p,N * T_tail.
//!
//! Losses per ray: rgb = |C_F - I|^2 / 3; airlight = mean over samples of |c_p,i - cbar|^2 / 3
//! with cbar = (z^2 I + lambda c_p0) / (z^2 + lambda) and l detached; clear entropy H(w_c / W)
//! (minimised, masked when W < mask); fog entropy -H(alpha_F / A) with sigma_c detached
//! (maximising the entropy; masked when A < mask); depth (D - D*)^2 where a target exists;
//! free space sum sigma_c,i delta_i over the segments that end before (1 - margin) D*, the clear
//! optical depth in front of a measured surface (line of sight: the sensor saw through it).
//! Entropy uses H = -sum p ln(p + 1e-10): p = 0 gives 0 and the gradient stays finite.
//!
//! The gradients are the losses' exact ones but for one stop: a segment whose clear
//! transmittance before it is below [`FIELD_GRAD_STOP_T`] gives the clear scene (`sigma_c`,
//! `c_c`) no gradient. That is where a render stops evaluating the networks (early ray
//! termination), so training does not learn from it either (instant-ngp's termination): the
//! exact gradient there carries the factor T_c < 1e-4, and the grid's backward scatter skips
//! rows whose gradient is exactly zero.

use serde::{Deserialize, Serialize};

const ENTROPY_EPS: f64 = 1e-10;

/// Clear transmittance below which a segment's clear scene gets no gradient (the module's
/// header says why; [`super::skipping::STOP_TAU`] is -ln of it; both kernels read it from
/// `clear_stop.glsl`).
pub const FIELD_GRAD_STOP_T: f64 = 1e-4;

/// One ray's samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RaySamples {
    /// Segment starts (metric distance from the origin).
    pub t: Vec<f64>,
    /// Segment lengths (metric).
    pub delta: Vec<f64>,
    /// Clear-scene density.
    pub sigma_c: Vec<f64>,
    /// Clear-scene colour.
    pub c_c: Vec<[f64; 3]>,
    /// Medium density.
    pub sigma_p: Vec<f64>,
    /// Medium colour.
    pub c_p: Vec<[f64; 3]>,
}

/// What lies beyond the last segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tail {
    /// Medium density of the tail.
    pub sigma_p: f64,
    /// Tail length (f64::INFINITY for the sky).
    pub length: f64,
    /// Medium colour of the tail.
    pub c_p: [f64; 3],
    /// Background (sky) colour seen through everything.
    pub c_bg: [f64; 3],
}

/// How the airlight target weighs the pixel against the global airlight c_p0 (Eq. 20).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AirlightWeighting {
    /// z = (1 - l) / l: trust the pixel where transmission l -> 0, fall back to c_p0 as l -> 1.
    #[default]
    Physical,
    /// z = 1 / (l - 1), as printed in the paper (largest pixel weight where l is high).
    Printed,
}

/// Loss weights and options (all applied exactly once).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// psi1, foggy photometric loss.
    pub rgb: f64,
    /// psi2, airlight loss.
    pub airlight: f64,
    /// psi3, clear-weight entropy (minimised).
    pub clear_entropy: f64,
    /// psi4, foggy-alpha entropy (maximised).
    pub fog_entropy: f64,
    /// psi5, depth loss.
    pub depth: f64,
    /// Weight of the free-space loss: the clear optical depth in front of a measured surface.
    /// The depth loss constrains only the mean of the clear weights, so faint clear density
    /// in the air before a surface costs it almost nothing; left there, it dims the dehazed
    /// view and fills the occupancy grid that empty-space skipping reads.
    pub free_space: f64,
    /// Relative margin before the measured depth inside which the free-space loss does not
    /// reach: a segment counts only where it ends before (1 - margin) D*. Covers the depth
    /// sensor's error (stereo grows with the square of the distance).
    pub free_space_margin: f64,
    /// lambda of Eq. 20. The default 100 leaves the target at c_p0 until l < 0.09 (z^2 > 100):
    /// with lambda = 1 every half-transmitting ray pulled the airlight halfway to its own pixel,
    /// so the dark road biased it 0.02 low, and every inversion through l amplified that
    /// bias by (1 - l) / l.
    pub airlight_lambda: f64,
    /// Which z of Eq. 20.
    pub airlight_weighting: AirlightWeighting,
    /// Entropy terms are skipped on rays whose total weight is below this.
    pub entropy_mask: f64,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            rgb: 1.0,
            airlight: 1.0,
            clear_entropy: 1e-3,
            fog_entropy: 1e-4,
            depth: 1e-3,
            free_space: 1e-2,
            free_space_margin: 0.1,
            airlight_lambda: 100.0,
            airlight_weighting: AirlightWeighting::Physical,
            entropy_mask: 0.05,
        }
    }
}

impl LossConfig {
    /// Rejects weights that would make every gradient NaN or turn a loss around, naming the
    /// field: weights finite and >= 0, lambda finite and > 0, margin in [0, 1).
    pub fn validate(&self) -> crate::Result<()> {
        let weights = [
            ("rgb", self.rgb),
            ("airlight", self.airlight),
            ("clear_entropy", self.clear_entropy),
            ("fog_entropy", self.fog_entropy),
            ("depth", self.depth),
            ("free_space", self.free_space),
            ("entropy_mask", self.entropy_mask),
        ];
        if let Some((name, v)) = weights.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(crate::Error::Config(format!("loss.{name} {v} must be finite and >= 0")));
        }
        if !(self.airlight_lambda.is_finite() && self.airlight_lambda > 0.0) {
            return Err(crate::Error::Config(format!("loss.airlight_lambda {} must be > 0", self.airlight_lambda)));
        }
        if !(0.0..1.0).contains(&self.free_space_margin) {
            return Err(crate::Error::Config(format!(
                "loss.free_space_margin {} not in [0, 1)",
                self.free_space_margin
            )));
        }
        Ok(())
    }
}

/// Targets of one ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayTarget {
    /// Observed (foggy) pixel.
    pub pixel: [f64; 3],
    /// Metric distance along the ray to the surface, if measured.
    pub depth: Option<f64>,
    /// Global airlight prior c_p0 (dark channel prior).
    pub airlight_prior: [f64; 3],
}

/// Rendered quantities of one ray.
#[derive(Debug, Clone, PartialEq)]
pub struct RayRender {
    /// Foggy colour.
    pub foggy: [f64; 3],
    /// Clear (dehazed) colour.
    pub clear: [f64; 3],
    /// Expected clear-scene distance, Eq. 24.
    pub depth: f64,
    /// Koschmieder transmission l.
    pub transmission: f64,
    /// Accumulated clear opacity W = sum w_c.
    pub opacity: f64,
    /// Clear weights w_c.
    pub clear_weights: Vec<f64>,
    /// Foggy weights T_F,i * alpha_F,i.
    pub foggy_weights: Vec<f64>,
    /// Foggy transmittance after the last segment.
    pub foggy_remaining: f64,
    /// Clear transmittance after the last segment.
    pub clear_remaining: f64,
}

/// The loss terms of one ray (unweighted) and their weighted sum.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RayLoss {
    /// |C_F - I|^2 / 3.
    pub rgb: f64,
    /// Airlight loss.
    pub airlight: f64,
    /// Clear entropy (0 when masked).
    pub clear_entropy: f64,
    /// Negative foggy entropy (0 when masked).
    pub fog_entropy: f64,
    /// Depth loss (0 without a target).
    pub depth: f64,
    /// Free-space loss (0 without a target).
    pub free_space: f64,
    /// Weighted sum.
    pub total: f64,
}

/// Gradients of the weighted total loss of one ray.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RayGrads {
    /// d/d sigma_c.
    pub sigma_c: Vec<f64>,
    /// d/d c_c.
    pub c_c: Vec<[f64; 3]>,
    /// d/d sigma_p.
    pub sigma_p: Vec<f64>,
    /// d/d c_p.
    pub c_p: Vec<[f64; 3]>,
    /// d/d tail sigma_p.
    pub tail_sigma_p: f64,
    /// d/d tail c_p.
    pub tail_c_p: [f64; 3],
    /// d/d c_bg.
    pub c_bg: [f64; 3],
}

/// `(1 - e^{-x}) / x` and its derivative, stable near 0.
fn g_and_dg(x: f64) -> (f64, f64) {
    if x < 1e-4 {
        (1.0 - x / 2.0 + x * x / 6.0, -0.5 + x / 3.0 - x * x / 8.0)
    } else {
        let e = (-x).exp();
        let g = -(-x).exp_m1() / x;
        (g, (x * e - (1.0 - e)) / (x * x))
    }
}

/// phi(sigma, delta) = (1 - e^{-sigma delta}) / sigma and d phi / d sigma.
fn phi(sigma: f64, delta: f64) -> (f64, f64) {
    let (g, dg) = g_and_dg(sigma * delta);
    (delta * g, delta * delta * dg)
}

fn tail_transmittance(tail: &Tail, k: f64) -> f64 {
    let s = tail.sigma_p * k;
    if s == 0.0 {
        1.0
    } else {
        (-s * tail.length).exp()
    }
}

/// Renders one ray with the medium scaled by `k` (k = 0: dehazed; 1: as fitted).
pub fn render(ray: &RaySamples, tail: &Tail, k: f64) -> RayRender {
    let n = ray.t.len();
    let (mut tf, mut tc, mut tp) = (1.0f64, 1.0f64, 1.0f64);
    let mut foggy = [0.0; 3];
    let mut clear = [0.0; 3];
    let (mut depth, mut transmission, mut opacity) = (0.0, 0.0, 0.0);
    let mut clear_weights = Vec::with_capacity(n);
    let mut foggy_weights = Vec::with_capacity(n);
    for i in 0..n {
        let (sc, sp, d) = (ray.sigma_c[i], k * ray.sigma_p[i], ray.delta[i]);
        let (ph, _) = phi(sc + sp, d);
        for c in 0..3 {
            foggy[c] += tf * ph * (sc * ray.c_c[i][c] + sp * ray.c_p[i][c]);
        }
        foggy_weights.push(tf * -(-(sc + sp) * d).exp_m1());
        let wc = tc * -(-sc * d).exp_m1();
        clear_weights.push(wc);
        for c in 0..3 {
            clear[c] += wc * ray.c_c[i][c];
        }
        depth += wc * (ray.t[i] + 0.5 * d);
        transmission += wc * tp;
        opacity += wc;
        tf *= (-(sc + sp) * d).exp();
        tc *= (-sc * d).exp();
        tp *= (-sp * d).exp();
    }
    let tt = tail_transmittance(tail, k);
    for c in 0..3 {
        foggy[c] += tf * ((1.0 - tt) * tail.c_p[c] + tt * tail.c_bg[c]);
        clear[c] += tc * tail.c_bg[c];
    }
    transmission += tc * tp * tt;
    RayRender {
        foggy,
        clear,
        depth,
        // As the kernel reports it: at most 1 (the sum is 1 without a medium).
        transmission: transmission.clamp(0.0, 1.0),
        opacity,
        clear_weights,
        foggy_weights,
        foggy_remaining: tf,
        clear_remaining: tc,
    }
}

/// Normalised entropy H(x / sum x) with H = -sum p ln(p + eps), and dH/dx.
fn entropy_and_grad(x: &[f64]) -> (f64, Vec<f64>) {
    let s: f64 = x.iter().sum();
    if s <= 0.0 {
        return (0.0, vec![0.0; x.len()]);
    }
    let p: Vec<f64> = x.iter().map(|v| v / s).collect();
    let h = -p.iter().map(|&q| q * (q + ENTROPY_EPS).ln()).sum::<f64>();
    let hp: Vec<f64> = p.iter().map(|&q| -(q + ENTROPY_EPS).ln() - q / (q + ENTROPY_EPS)).collect();
    let mean: f64 = p.iter().zip(&hp).map(|(q, g)| q * g).sum();
    (h, hp.iter().map(|g| (g - mean) / s).collect())
}

/// The airlight target cbar of Eq. 20 for transmission `l`.
pub fn airlight_target(
    pixel: [f64; 3],
    prior: [f64; 3],
    l: f64,
    lambda: f64,
    weighting: AirlightWeighting,
) -> [f64; 3] {
    let z2 = match weighting {
        AirlightWeighting::Physical => {
            let l = l.clamp(1e-6, 1.0);
            ((1.0 - l) / l).powi(2)
        }
        AirlightWeighting::Printed => {
            let d = (l - 1.0).min(-1e-6);
            1.0 / (d * d)
        }
    };
    let z2 = z2.min(1e12);
    [0, 1, 2].map(|c| (z2 * pixel[c] + lambda * prior[c]) / (z2 + lambda))
}

/// Backward through weights w_i = T_i alpha_i of optical depths tau_i: given dL/dw_i = v_i and
/// the sensitivity v_bg to the remaining transmittance T_N, returns dL/dtau_j =
/// T_{j+1} v_j - sum_{i>j} w_i v_i - T_N v_bg (T_{j+1} = transmittance after segment j).
fn weights_backward(w: &[f64], t_after: &[f64], v: &[f64], v_bg: f64, t_n: f64) -> Vec<f64> {
    let n = w.len();
    let mut out = vec![0.0; n];
    let mut suffix = t_n * v_bg;
    for j in (0..n).rev() {
        out[j] = t_after[j] * v[j] - suffix;
        suffix += w[j] * v[j];
    }
    out
}

/// The values that the losses treat as constants (stop-gradient): sigma_c inside the fog
/// entropy, and the transmission l inside the airlight target.
#[derive(Debug, Clone, PartialEq)]
pub struct Detached {
    /// sigma_c as seen by the fog entropy.
    pub sigma_c: Vec<f64>,
    /// l as seen by the airlight target.
    pub transmission: f64,
}

impl Detached {
    /// The detached values of a ray: its own.
    pub fn of(ray: &RaySamples, tail: &Tail) -> Detached {
        Detached { sigma_c: ray.sigma_c.clone(), transmission: render(ray, tail, 1.0).transmission }
    }
}

/// Loss of one ray and its gradients (weighted by `cfg`).
pub fn loss_and_grad(ray: &RaySamples, tail: &Tail, target: &RayTarget, cfg: &LossConfig) -> (RayLoss, RayGrads) {
    loss_and_grad_detached(ray, tail, target, cfg, &Detached::of(ray, tail))
}

/// [`loss_and_grad`] with the stop-gradient values given explicitly (finite-difference checks
/// hold them fixed, which is what stop-gradient means).
pub fn loss_and_grad_detached(
    ray: &RaySamples,
    tail: &Tail,
    target: &RayTarget,
    cfg: &LossConfig,
    detached: &Detached,
) -> (RayLoss, RayGrads) {
    let n = ray.t.len();
    let r = render(ray, tail, 1.0);
    let mut g = RayGrads {
        sigma_c: vec![0.0; n],
        c_c: vec![[0.0; 3]; n],
        sigma_p: vec![0.0; n],
        c_p: vec![[0.0; 3]; n],
        ..Default::default()
    };
    let mut loss = RayLoss::default();

    // Transmittances before/after each segment, foggy and clear.
    let (mut tf_before, mut tc_after) = (vec![0.0; n], vec![0.0; n]);
    let (mut tf, mut tc) = (1.0, 1.0);
    for i in 0..n {
        tf_before[i] = tf;
        tf *= (-(ray.sigma_c[i] + ray.sigma_p[i]) * ray.delta[i]).exp();
        tc *= (-ray.sigma_c[i] * ray.delta[i]).exp();
        tc_after[i] = tc;
    }
    let tt = tail_transmittance(tail, 1.0);

    // --- rgb (foggy composite) ---
    let diff: [f64; 3] = [0, 1, 2].map(|c| r.foggy[c] - target.pixel[c]);
    loss.rgb = diff.iter().map(|d| d * d).sum::<f64>() / 3.0;
    let gc: [f64; 3] = diff.map(|d| cfg.rgb * 2.0 * d / 3.0);
    // Sensitivity of C_F to T_F after each segment: suffix of contributions.
    let mut suffix = [0, 1, 2].map(|c| gc[c] * ((1.0 - tt) * tail.c_p[c] + tt * tail.c_bg[c])).iter().sum::<f64>() * tf;
    for i in (0..n).rev() {
        let (sc, sp, d) = (ray.sigma_c[i], ray.sigma_p[i], ray.delta[i]);
        let (ph, dph) = phi(sc + sp, d);
        let m: [f64; 3] = [0, 1, 2].map(|c| sc * ray.c_c[i][c] + sp * ray.c_p[i][c]);
        let gm: f64 = (0..3).map(|c| gc[c] * m[c]).sum();
        let gcc: f64 = (0..3).map(|c| gc[c] * ray.c_c[i][c]).sum();
        let gcp: f64 = (0..3).map(|c| gc[c] * ray.c_p[i][c]).sum();
        let tb = tf_before[i];
        // d tau_i through the transmittance of everything behind segment i.
        let through_t = -d * suffix;
        g.sigma_c[i] += tb * (dph * gm + ph * gcc) + through_t;
        g.sigma_p[i] += tb * (dph * gm + ph * gcp) + through_t;
        for c in 0..3 {
            g.c_c[i][c] += tb * ph * sc * gc[c];
            g.c_p[i][c] += tb * ph * sp * gc[c];
        }
        suffix += tb * ph * gm;
    }
    for c in 0..3 {
        g.tail_c_p[c] += tf * (1.0 - tt) * gc[c];
        g.c_bg[c] += tf * tt * gc[c];
    }
    if tail.sigma_p != 0.0 && tail.length.is_finite() {
        let gb: f64 = (0..3).map(|c| gc[c] * (tail.c_bg[c] - tail.c_p[c])).sum();
        g.tail_sigma_p += tf * gb * (-tail.length * tt);
    }

    // --- clear-weight terms: entropy and depth, through dL/dw_c ---
    let mut dw = vec![0.0; n];
    if r.opacity >= cfg.entropy_mask && n > 0 {
        let (h, dh) = entropy_and_grad(&r.clear_weights);
        loss.clear_entropy = h;
        for i in 0..n {
            dw[i] += cfg.clear_entropy * dh[i];
        }
    }
    if let Some(dt) = target.depth {
        let e = r.depth - dt;
        loss.depth = e * e;
        for i in 0..n {
            dw[i] += cfg.depth * 2.0 * e * (ray.t[i] + 0.5 * ray.delta[i]);
        }
    }
    let dtau_c = weights_backward(&r.clear_weights, &tc_after, &dw, 0.0, tc);
    for i in 0..n {
        g.sigma_c[i] += dtau_c[i] * ray.delta[i];
    }

    // --- free space: clear optical depth of the segments wholly before the measured surface ---
    if let Some(dt) = target.depth {
        let end = (1.0 - cfg.free_space_margin) * dt;
        for i in (0..n).filter(|&i| ray.t[i] + ray.delta[i] <= end) {
            loss.free_space += ray.sigma_c[i] * ray.delta[i];
            g.sigma_c[i] += cfg.free_space * ray.delta[i];
        }
    }

    // --- fog entropy over alpha_F, gradient to sigma_p only (sigma_c detached) ---
    let sc_fixed = &detached.sigma_c;
    let alphas: Vec<f64> = (0..n).map(|i| -(-(sc_fixed[i] + ray.sigma_p[i]) * ray.delta[i]).exp_m1()).collect();
    if alphas.iter().sum::<f64>() >= cfg.entropy_mask && n > 0 {
        let (h, dh) = entropy_and_grad(&alphas);
        loss.fog_entropy = -h;
        for i in 0..n {
            let dalpha = ray.delta[i] * (-(sc_fixed[i] + ray.sigma_p[i]) * ray.delta[i]).exp();
            g.sigma_p[i] += -cfg.fog_entropy * dh[i] * dalpha;
        }
    }

    // --- airlight: c_p towards cbar, with l detached ---
    if n > 0 {
        let cbar = airlight_target(
            target.pixel,
            target.airlight_prior,
            detached.transmission,
            cfg.airlight_lambda,
            cfg.airlight_weighting,
        );
        let mut sum = 0.0;
        for i in 0..n {
            for c in 0..3 {
                let e = ray.c_p[i][c] - cbar[c];
                sum += e * e;
                g.c_p[i][c] += cfg.airlight * 2.0 * e / (3.0 * n as f64);
            }
        }
        loss.airlight = sum / (3.0 * n as f64);
    }

    // No gradient to the clear scene behind clear transmittance FIELD_GRAD_STOP_T.
    let mut tc_before = 1.0;
    for i in 0..n {
        if tc_before < FIELD_GRAD_STOP_T {
            g.sigma_c[i] = 0.0;
            g.c_c[i] = [0.0; 3];
        }
        tc_before = tc_after[i];
    }

    loss.total = cfg.rgb * loss.rgb
        + cfg.airlight * loss.airlight
        + cfg.clear_entropy * loss.clear_entropy
        + cfg.fog_entropy * loss.fog_entropy
        + cfg.depth * loss.depth
        + cfg.free_space * loss.free_space;
    (loss, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Lcg;

    fn no_tail() -> Tail {
        Tail { sigma_p: 0.0, length: f64::INFINITY, c_p: [0.0; 3], c_bg: [0.0; 3] }
    }

    fn one(t: f64, delta: f64, sigma_c: f64, c_c: [f64; 3], sigma_p: f64, c_p: [f64; 3]) -> RaySamples {
        RaySamples {
            t: vec![t],
            delta: vec![delta],
            sigma_c: vec![sigma_c],
            c_c: vec![c_c],
            sigma_p: vec![sigma_p],
            c_p: vec![c_p],
        }
    }

    #[test]
    fn worked_example_half_opaque_segment() {
        let d = 2.0;
        let ray = one(4.0, d, std::f64::consts::LN_2 / d, [1.0, 0.5, 0.0], 0.0, [0.0; 3]);
        let r = render(&ray, &Tail { c_bg: [0.2; 3], ..no_tail() }, 1.0);
        assert!((r.clear[0] - (0.5 + 0.5 * 0.2)).abs() < 1e-12);
        assert!((r.clear[1] - (0.25 + 0.1)).abs() < 1e-12);
        assert_eq!(r.clear, r.foggy);
        assert!((r.depth - 0.5 * 5.0).abs() < 1e-12);
        assert!((r.opacity - 0.5).abs() < 1e-12);
        assert!((r.transmission - 1.0).abs() < 1e-12, "no medium: l = 1");
    }

    #[test]
    fn pure_medium_to_infinity_is_the_airlight_and_koschmieder_holds() {
        let a = [0.7, 0.75, 0.8];
        let sigma = 0.05;
        // Empty space sampled as medium-only segments up to 30 m, then the infinite tail.
        let mut ray = RaySamples::default();
        for i in 0..6 {
            ray.t.push(5.0 * i as f64);
            ray.delta.push(5.0);
            ray.sigma_c.push(0.0);
            ray.c_c.push([0.0; 3]);
            ray.sigma_p.push(sigma);
            ray.c_p.push(a);
        }
        let tail = Tail { sigma_p: sigma, length: f64::INFINITY, c_p: a, c_bg: [0.1, 0.2, 0.9] };
        let r = render(&ray, &tail, 1.0);
        for c in 0..3 {
            assert!((r.foggy[c] - a[c]).abs() < 1e-12, "sky in homogeneous fog must be the airlight");
        }
        assert!(r.transmission.abs() < 1e-12);
        // An opaque surface at 20 m: C_F = l C + (1 - l) A with l = exp(-sigma 20).
        let surf = [0.3, 0.1, 0.05];
        let mut ray2 = RaySamples::default();
        for i in 0..4 {
            ray2.t.push(5.0 * i as f64);
            ray2.delta.push(5.0);
            ray2.sigma_c.push(0.0);
            ray2.c_c.push([0.0; 3]);
            ray2.sigma_p.push(sigma);
            ray2.c_p.push(a);
        }
        ray2.t.push(20.0);
        ray2.delta.push(0.01);
        ray2.sigma_c.push(1e5);
        ray2.c_c.push(surf);
        ray2.sigma_p.push(sigma);
        ray2.c_p.push(a);
        let r = render(&ray2, &tail, 1.0);
        let l = (-sigma * 20.0f64).exp();
        for c in 0..3 {
            assert!((r.foggy[c] - (l * surf[c] + (1.0 - l) * a[c])).abs() < 1e-6);
            assert!((r.clear[c] - surf[c]).abs() < 1e-9);
        }
        assert!((r.transmission - l).abs() < 1e-6);
        assert!((r.depth - 20.005).abs() < 1e-6);
        let dehazed = render(&ray2, &tail, 0.0);
        for c in 0..3 {
            assert!((dehazed.foggy[c] - dehazed.clear[c]).abs() < 1e-12, "fog scale 0 is the dehazed render");
        }
    }

    fn random_ray(rng: &mut Lcg, n: usize, scale: f64) -> (RaySamples, Tail, RayTarget) {
        let mut ray = RaySamples::default();
        let mut t = 1.0;
        let u = |rng: &mut Lcg| 0.5 * (rng.next_signed() + 1.0);
        for _ in 0..n {
            let d = 0.1 + u(rng);
            ray.t.push(t);
            ray.delta.push(d);
            t += d;
            ray.sigma_c.push(scale * u(rng));
            ray.c_c.push([u(rng), u(rng), u(rng)]);
            ray.sigma_p.push(0.2 * u(rng));
            ray.c_p.push([u(rng), u(rng), u(rng)]);
        }
        let tail = Tail {
            sigma_p: 0.1 * u(rng),
            length: 3.0 + u(rng),
            c_p: [u(rng), u(rng), u(rng)],
            c_bg: [u(rng), u(rng), u(rng)],
        };
        let target = RayTarget {
            pixel: [u(rng), u(rng), u(rng)],
            depth: Some(2.0 + 3.0 * u(rng)),
            airlight_prior: [0.8, 0.8, 0.85],
        };
        (ray, tail, target)
    }

    #[test]
    fn energy_is_conserved() {
        let mut rng = Lcg(4);
        for scale in [0.0, 0.1, 1.0, 50.0] {
            let (ray, tail, _) = random_ray(&mut rng, 12, scale);
            let r = render(&ray, &tail, 1.0);
            let wf: f64 = r.foggy_weights.iter().sum::<f64>() + r.foggy_remaining;
            let wc: f64 = r.clear_weights.iter().sum::<f64>() + r.clear_remaining;
            assert!((wf - 1.0).abs() < 1e-12 && (wc - 1.0).abs() < 1e-12, "scale {scale}: {wf} {wc}");
        }
    }

    #[test]
    fn hard_cases_stay_finite() {
        let tail = Tail { sigma_p: 1e9, length: f64::INFINITY, c_p: [0.5; 3], c_bg: [1.0; 3] };
        for (sc, sp, d) in [(1e12, 0.0, 1.0), (0.0, 1e12, 1.0), (0.0, 0.0, 0.0), (5.0, 5.0, 0.0), (1e-300, 0.0, 1e-300)]
        {
            let ray = one(0.0, d, sc, [0.2; 3], sp, [0.9; 3]);
            let target = RayTarget { pixel: [0.5; 3], depth: Some(1.0), airlight_prior: [0.8; 3] };
            let r = render(&ray, &tail, 1.0);
            let (l, g) = loss_and_grad(&ray, &tail, &target, &LossConfig::default());
            let all = r.foggy.iter().chain(&r.clear).chain([&r.depth, &r.transmission, &l.total]);
            assert!(all.into_iter().all(|v| v.is_finite()), "({sc}, {sp}, {d}): {r:?} {l:?}");
            let grads = g.sigma_c.iter().chain(&g.sigma_p).chain(g.c_c.iter().flatten()).chain(g.c_p.iter().flatten());
            assert!(grads.into_iter().all(|v| v.is_finite()), "({sc}, {sp}, {d}): {g:?}");
        }
    }

    /// Central differences of the weighted total loss, against the analytic gradient. The
    /// step is relative to the variable (near sigma -> 0 the entropy terms curve sharply).
    fn check_gradients(ray: &RaySamples, tail: &Tail, target: &RayTarget, cfg: &LossConfig, what: &str) {
        let (_, g) = loss_and_grad(ray, tail, target, cfg);
        let fixed = Detached::of(ray, tail);
        let f = |r: &RaySamples, t: &Tail| loss_and_grad_detached(r, t, target, cfg, &fixed).0.total;
        let step = |x: f64| (1e-4 * x.abs()).clamp(1e-10, 1e-6);
        let check = |name: String, analytic: f64, h: f64, up: f64, down: f64| {
            let fd = (up - down) / (2.0 * h);
            assert!((fd - analytic).abs() <= 1e-5 * (1.0 + fd.abs()), "{what}: {name}: fd {fd} vs analytic {analytic}");
        };
        // Behind clear transmittance FIELD_GRAD_STOP_T the clear scene's gradient is stopped:
        // zero, where the exact one is small (it carries the factor T_c).
        let mut tc = 1.0;
        let stopped: Vec<bool> = (0..ray.t.len())
            .map(|i| {
                let s = tc < FIELD_GRAD_STOP_T;
                tc *= (-ray.sigma_c[i] * ray.delta[i]).exp();
                s
            })
            .collect();
        let largest = g.sigma_c.iter().chain(g.c_c.iter().flatten()).fold(0.0f64, |m, v| m.max(v.abs()));
        let check_clear = |name: String, i: usize, analytic: f64, h: f64, up: f64, down: f64| {
            if stopped[i] {
                let fd = (up - down) / (2.0 * h);
                assert!(analytic == 0.0, "{what}: {name}: stopped, yet {analytic}");
                assert!(fd.abs() <= 1e-3 * (1.0 + largest), "{what}: {name}: stopped where fd {fd} is not small");
            } else {
                check(name, analytic, h, up, down);
            }
        };
        for i in 0..ray.t.len() {
            let h = step(ray.sigma_c[i]);
            let (mut a, mut b) = (ray.clone(), ray.clone());
            a.sigma_c[i] += h;
            b.sigma_c[i] -= h;
            check_clear(format!("sigma_c[{i}]"), i, g.sigma_c[i], h, f(&a, tail), f(&b, tail));
            let h = step(ray.sigma_p[i]);
            let (mut a, mut b) = (ray.clone(), ray.clone());
            a.sigma_p[i] += h;
            b.sigma_p[i] -= h;
            check(format!("sigma_p[{i}]"), g.sigma_p[i], h, f(&a, tail), f(&b, tail));
            for c in 0..3 {
                let h = 1e-6;
                let (mut a, mut b) = (ray.clone(), ray.clone());
                a.c_c[i][c] += h;
                b.c_c[i][c] -= h;
                check_clear(format!("c_c[{i}][{c}]"), i, g.c_c[i][c], h, f(&a, tail), f(&b, tail));
                let (mut a, mut b) = (ray.clone(), ray.clone());
                a.c_p[i][c] += h;
                b.c_p[i][c] -= h;
                check(format!("c_p[{i}][{c}]"), g.c_p[i][c], h, f(&a, tail), f(&b, tail));
            }
        }
        let h = 1e-6;
        for c in 0..3 {
            let (mut a, mut b) = (*tail, *tail);
            a.c_bg[c] += h;
            b.c_bg[c] -= h;
            check(format!("c_bg[{c}]"), g.c_bg[c], h, f(ray, &a), f(ray, &b));
            let (mut a, mut b) = (*tail, *tail);
            a.c_p[c] += h;
            b.c_p[c] -= h;
            check(format!("tail c_p[{c}]"), g.tail_c_p[c], h, f(ray, &a), f(ray, &b));
        }
        let h = step(tail.sigma_p);
        let (mut a, mut b) = (*tail, *tail);
        a.sigma_p += h;
        b.sigma_p -= h;
        check("tail sigma_p".into(), g.tail_sigma_p, h, f(ray, &a), f(ray, &b));
    }

    #[test]
    fn the_clear_scene_behind_clear_termination_gets_no_gradient_and_the_rest_its_exact_one() {
        let mut rng = Lcg(31);
        let all =
            LossConfig { clear_entropy: 0.05, fog_entropy: 0.02, depth: 0.01, free_space: 0.02, ..Default::default() };
        let mut stopped = 0;
        for _ in 0..4 {
            // Dense enough that the clear transmittance falls below 1e-4 within the ray.
            let (ray, tail, target) = random_ray(&mut rng, 9, 12.0);
            let (_, g) = loss_and_grad(&ray, &tail, &target, &all);
            let mut tc = 1.0;
            for i in 0..ray.t.len() {
                if tc < FIELD_GRAD_STOP_T {
                    stopped += 1;
                    assert!(g.sigma_c[i] == 0.0 && g.c_c[i] == [0.0; 3], "segment {i}: {g:?}");
                    assert!(g.sigma_p[i] != 0.0, "the medium keeps its gradient behind the stop");
                }
                tc *= (-ray.sigma_c[i] * ray.delta[i]).exp();
            }
            check_gradients(&ray, &tail, &target, &all, "dense ray");
        }
        assert!(stopped >= 8, "only {stopped} segments behind the stop");
    }

    #[test]
    fn every_loss_gradient_matches_central_differences() {
        let mut rng = Lcg(12);
        let all = LossConfig {
            rgb: 1.0,
            airlight: 0.3,
            clear_entropy: 0.05,
            fog_entropy: 0.02,
            depth: 0.01,
            free_space: 0.02,
            ..Default::default()
        };
        for (k, scale) in [0.05, 0.5, 3.0].iter().enumerate() {
            let (ray, tail, target) = random_ray(&mut rng, 7, *scale);
            // Each term alone, so a wrong term cannot hide behind another.
            for (name, cfg) in [
                (
                    "rgb",
                    LossConfig {
                        rgb: 1.0,
                        airlight: 0.0,
                        clear_entropy: 0.0,
                        fog_entropy: 0.0,
                        depth: 0.0,
                        free_space: 0.0,
                        ..all
                    },
                ),
                (
                    "clear entropy",
                    LossConfig {
                        rgb: 0.0,
                        airlight: 0.0,
                        clear_entropy: 1.0,
                        fog_entropy: 0.0,
                        depth: 0.0,
                        free_space: 0.0,
                        ..all
                    },
                ),
                (
                    "fog entropy",
                    LossConfig {
                        rgb: 0.0,
                        airlight: 0.0,
                        clear_entropy: 0.0,
                        fog_entropy: 1.0,
                        depth: 0.0,
                        free_space: 0.0,
                        ..all
                    },
                ),
                (
                    "depth",
                    LossConfig {
                        rgb: 0.0,
                        airlight: 0.0,
                        clear_entropy: 0.0,
                        fog_entropy: 0.0,
                        depth: 1.0,
                        free_space: 0.0,
                        ..all
                    },
                ),
                (
                    "airlight",
                    LossConfig {
                        rgb: 0.0,
                        airlight: 1.0,
                        clear_entropy: 0.0,
                        fog_entropy: 0.0,
                        depth: 0.0,
                        free_space: 0.0,
                        ..all
                    },
                ),
                (
                    "free space",
                    LossConfig {
                        rgb: 0.0,
                        airlight: 0.0,
                        clear_entropy: 0.0,
                        fog_entropy: 0.0,
                        depth: 0.0,
                        free_space: 1.0,
                        ..all
                    },
                ),
            ] {
                check_gradients(&ray, &tail, &target, &cfg, &format!("{name} {k}"));
            }
            check_gradients(&ray, &tail, &target, &all, &format!("all terms, density scale {scale}"));
        }
        // Hard regimes: near-opaque (T -> 0) and near-empty (sigma -> 0) rays.
        let (mut ray, tail, target) = random_ray(&mut rng, 6, 1.0);
        ray.sigma_c.iter_mut().for_each(|s| *s *= 8.0);
        check_gradients(&ray, &tail, &target, &all, "near T -> 0");
        let (mut ray, tail, target) = random_ray(&mut rng, 6, 1.0);
        ray.sigma_c.iter_mut().for_each(|s| *s *= 1e-3);
        ray.sigma_p.iter_mut().for_each(|s| *s *= 1e-3);
        check_gradients(&ray, &tail, &target, &LossConfig { entropy_mask: 0.0, ..all }, "near sigma -> 0");
    }

    #[test]
    fn loss_settings_that_cannot_train_are_rejected() {
        LossConfig::default().validate().unwrap();
        for bad in [
            LossConfig { depth: f64::NAN, ..Default::default() },
            LossConfig { free_space: -1.0, ..Default::default() },
            LossConfig { rgb: f64::INFINITY, ..Default::default() },
            LossConfig { free_space_margin: 1.0, ..Default::default() },
            LossConfig { airlight_lambda: 0.0, ..Default::default() },
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains("loss."), "{e}");
        }
    }

    #[test]
    fn free_space_counts_the_clear_optical_depth_before_the_margin_only() {
        // Segments [1, 2), [2, 3), [3, 4), [4, 5) with density 1, 2, 4, 8; surface at 4.4 with
        // margin 0.1: only segments ending by 3.96 count, the first two (optical depth 3).
        let mut ray = RaySamples::default();
        for (i, sc) in [1.0, 2.0, 4.0, 8.0].into_iter().enumerate() {
            let rest = one(1.0 + i as f64, 1.0, sc, [0.5; 3], 0.1, [0.8; 3]);
            ray.t.extend(rest.t);
            ray.delta.extend(rest.delta);
            ray.sigma_c.extend(rest.sigma_c);
            ray.c_c.extend(rest.c_c);
            ray.sigma_p.extend(rest.sigma_p);
            ray.c_p.extend(rest.c_p);
        }
        let only = LossConfig {
            rgb: 0.0,
            airlight: 0.0,
            clear_entropy: 0.0,
            fog_entropy: 0.0,
            depth: 0.0,
            ..Default::default()
        };
        let cfg = LossConfig { free_space: 0.5, free_space_margin: 0.1, ..only };
        let mut target = RayTarget { pixel: [0.5; 3], depth: Some(4.4), airlight_prior: [0.8; 3] };
        let (l, g) = loss_and_grad(&ray, &no_tail(), &target, &cfg);
        assert!((l.free_space - 3.0).abs() < 1e-12 && (l.total - 1.5).abs() < 1e-12, "{l:?}");
        assert_eq!(g.sigma_c, vec![0.5, 0.5, 0.0, 0.0]);
        target.depth = None;
        let (l, g) = loss_and_grad(&ray, &no_tail(), &target, &cfg);
        assert!(l.free_space == 0.0 && g.sigma_c.iter().all(|&v| v == 0.0), "no target, no free space: {l:?}");
    }

    #[test]
    fn physical_airlight_weighting_trusts_the_pixel_in_dense_fog() {
        let (pixel, prior) = ([0.9, 0.9, 0.9], [0.5, 0.5, 0.5]);
        let dense = airlight_target(pixel, prior, 0.01, 1.0, AirlightWeighting::Physical);
        let clear = airlight_target(pixel, prior, 0.99, 1.0, AirlightWeighting::Physical);
        assert!((dense[0] - 0.9).abs() < 1e-3 && (clear[0] - 0.5).abs() < 1e-3, "{dense:?} {clear:?}");
        let printed_clear = airlight_target(pixel, prior, 0.99, 1.0, AirlightWeighting::Printed);
        assert!((printed_clear[0] - 0.9).abs() < 1e-3, "the printed form trusts the pixel where l is high");
    }
}
