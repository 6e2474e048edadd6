//! f64 reference of the scene field's pieces: scene contraction, the multiresolution hash
//! encoding (forward and backward), spherical harmonics of the view direction, and the field
//! head that turns network outputs into densities and colours.
//!
//! Hash encoding, per level l with resolution N_l: u in [0,1]^3 is scaled to s = u N_l; the
//! cell corner is i0 = clamp(floor(s), 0, N_l - 1) and f = s - i0; the feature is the
//! trilinear blend of the 8 vertex entries. Vertex (x, y, z) indexes a dense table as
//! x + y (N+1) + z (N+1)^2 when (N+1)^3 fits the table, else the instant-ngp hash
//! (x * 1 ^ y * 2654435761 ^ z * 805459861) mod T (wrapping u32 arithmetic).

use crate::model::field_layout::{FieldLayout, GridLevel};

/// Points with |q|_inf <= 1 (q = (p - centre) / radius) are kept; beyond, the L-infinity
/// contraction q (2 - 1/n) / n maps all of space into the cube |q| < 2; the result is mapped
/// to [0, 1]^3 by q / 4 + 1/2. Used for the encoding only: integration stays metric.
pub fn contract(p: [f64; 3], centre: [f64; 3], radius: f64) -> [f64; 3] {
    let q = [0, 1, 2].map(|i| (p[i] - centre[i]) / radius);
    let n = q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let s = if n <= 1.0 { 1.0 } else { (2.0 - 1.0 / n) / n };
    q.map(|v| v * s / 4.0 + 0.5)
}

/// Vertex index within a level's table.
pub fn vertex_index(level: &GridLevel, v: [u32; 3]) -> u32 {
    if level.hashed {
        let h = v[0] ^ v[1].wrapping_mul(2_654_435_761) ^ v[2].wrapping_mul(805_459_861);
        h % level.entries
    } else {
        let n = level.resolution + 1;
        v[0] + v[1] * n + v[2] * n * n
    }
}

/// The 8 (table float offset of feature 0, weight) pairs of one level at u.
pub fn corners(level: &GridLevel, features: u32, u: [f64; 3]) -> [(u32, f64); 8] {
    let n = level.resolution;
    let mut i0 = [0u32; 3];
    let mut f = [0.0f64; 3];
    for a in 0..3 {
        let s = u[a].clamp(0.0, 1.0) * f64::from(n);
        let c = s.floor().clamp(0.0, f64::from(n - 1));
        i0[a] = c as u32;
        f[a] = s - c;
    }
    let mut out = [(0u32, 0.0f64); 8];
    for (k, slot) in out.iter_mut().enumerate() {
        let b = [(k & 1) as u32, ((k >> 1) & 1) as u32, ((k >> 2) & 1) as u32];
        let w = (0..3).map(|a| if b[a] == 1 { f[a] } else { 1.0 - f[a] }).product::<f64>();
        let idx = vertex_index(level, [i0[0] + b[0], i0[1] + b[1], i0[2] + b[2]]);
        *slot = (level.offset + idx * features, w);
    }
    out
}

/// Encodes u: `levels x features` values, level-major.
pub fn hash_encode(layout: &FieldLayout, params: &[f64], u: [f64; 3]) -> Vec<f64> {
    let nf = layout.config.grid.features;
    let mut out = vec![0.0; (layout.levels.len() as u32 * nf) as usize];
    for (l, level) in layout.levels.iter().enumerate() {
        for (off, w) in corners(level, nf, u) {
            for f in 0..nf {
                out[l * nf as usize + f as usize] += w * params[(off + f) as usize];
            }
        }
    }
    out
}

/// Accumulates d(encoding) into the table gradients.
pub fn hash_encode_backward(layout: &FieldLayout, u: [f64; 3], d_enc: &[f64], d_params: &mut [f64]) {
    let nf = layout.config.grid.features;
    for (l, level) in layout.levels.iter().enumerate() {
        for (off, w) in corners(level, nf, u) {
            for f in 0..nf {
                d_params[(off + f) as usize] += w * d_enc[l * nf as usize + f as usize];
            }
        }
    }
}

/// Real spherical harmonics up to degree 3 (16 values) of a unit direction, in the ordering
/// and normalisation of tiny-cuda-nn (constants kept at their published precision).
#[allow(clippy::excessive_precision)]
pub fn spherical_harmonics(d: [f64; 3]) -> [f64; 16] {
    let [x, y, z] = d;
    let (xx, yy, zz) = (x * x, y * y, z * z);
    [
        0.282_094_791_773_878_14,
        -0.488_602_511_902_919_87 * y,
        0.488_602_511_902_919_87 * z,
        -0.488_602_511_902_919_87 * x,
        1.092_548_430_592_079_2 * x * y,
        -1.092_548_430_592_079_2 * y * z,
        0.946_174_695_757_56 * zz - 0.315_391_565_252_52,
        -1.092_548_430_592_079_2 * x * z,
        0.546_274_215_296_039_59 * (xx - yy),
        0.590_043_589_926_643_52 * y * (-3.0 * xx + yy),
        2.890_611_442_640_553_8 * x * y * z,
        0.457_045_799_464_465_72 * y * (1.0 - 5.0 * zz),
        0.373_176_332_590_115_4 * z * (5.0 * zz - 3.0),
        0.457_045_799_464_465_72 * x * (1.0 - 5.0 * zz),
        1.445_305_721_320_276_9 * z * (xx - yy),
        0.590_043_589_926_643_52 * x * (-xx + 3.0 * yy),
    ]
}

/// Raw density is shifted so that a freshly initialised network (raw ~ 0) starts almost
/// transparent: sigma_c = exp(raw + DENSITY_SHIFT), 0.018 per unit at raw = 0. Mirrors
/// `spirv/kernels/field_head.glsl`.
pub const DENSITY_SHIFT: f64 = -4.0;
/// The exponent is clamped here (sigma_c <= 3.3e6 per unit); the gradient is that of the
/// clamped function (zero above the clamp).
pub const DENSITY_EXP_MAX: f64 = 15.0;

/// sigma_c from the raw density output and d sigma_c / d raw.
pub fn density(raw: f64) -> (f64, f64) {
    let x = raw + DENSITY_SHIFT;
    if x >= DENSITY_EXP_MAX {
        (DENSITY_EXP_MAX.exp(), 0.0)
    } else {
        let s = x.exp();
        (s, s)
    }
}

/// Vertex k (0..7) of the `field` medium grid cell containing u: (vertex index, weight). The
/// grid has `grid`^3 vertices, vertex (x, y, z) at (x, y, z) / (grid - 1).
pub fn medium_grid_corner(grid: u32, u: [f64; 3], k: usize) -> (u32, f64) {
    let n = f64::from(grid - 1);
    let mut w = 1.0;
    let mut v = [0u32; 3];
    for a in 0..3 {
        let s = u[a].clamp(0.0, 1.0) * n;
        let c = s.floor().clamp(0.0, n - 1.0);
        let f = s - c;
        let b = (k >> a) & 1;
        w *= if b == 1 { f } else { 1.0 - f };
        v[a] = c as u32 + b as u32;
    }
    (v[0] + v[1] * grid + v[2] * grid * grid, w)
}

/// log sigma_p of the `field` medium at u (trilinear over the grid values).
/// The `field` medium's airlight at `u`: sigmoid(global logit + trilinear offset of plane
/// 1 + c), per channel; `values` holds the grid's planes (see `MEDIUM_GRID_PLANES`).
pub fn medium_airlight(grid: u32, values: &[f64], global_logits: [f64; 3], u: [f64; 3]) -> [f64; 3] {
    let plane = grid.pow(3) as usize;
    [0, 1, 2].map(|c| sigmoid(global_logits[c] + medium_log_sigma(grid, &values[(1 + c) * plane..], u)))
}

/// Trilinear value of a grid plane at `u` (for plane 0: log sigma_p).
pub fn medium_log_sigma(grid: u32, values: &[f64], u: [f64; 3]) -> f64 {
    (0..8).map(|k| medium_grid_corner(grid, u, k)).map(|(i, w)| w * values[i as usize]).sum()
}

/// Logistic function.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::field_layout::{FieldConfig, HashGridConfig};
    use crate::rng::Lcg;

    #[test]
    fn contraction_keeps_the_inside_and_squeezes_infinity_onto_the_border() {
        let c = contract([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 10.0);
        assert_eq!(c, [0.5, 0.5, 0.5]);
        let inside = contract([5.0, 0.0, 0.0], [0.0; 3], 10.0);
        assert!((inside[0] - (0.5 + 0.125)).abs() < 1e-12);
        let far = contract([1e9, 0.0, 0.0], [0.0; 3], 10.0);
        assert!((far[0] - 1.0).abs() < 1e-6 && far.iter().all(|v| (0.0..=1.0).contains(v)));
        // Continuous across the unit cube's surface.
        let a = contract([10.0 - 1e-9, 0.0, 0.0], [0.0; 3], 10.0);
        let b = contract([10.0 + 1e-9, 0.0, 0.0], [0.0; 3], 10.0);
        assert!((a[0] - b[0]).abs() < 1e-9);
    }

    #[test]
    fn trilinear_weights_sum_to_one_and_hit_vertices_exactly() {
        let cfg = FieldConfig {
            grid: HashGridConfig { levels: 3, features: 2, log2_table: 10, base_resolution: 4, max_resolution: 16 },
            ..Default::default()
        };
        let l = cfg.layout().unwrap();
        let mut rng = Lcg(3);
        for _ in 0..50 {
            let u = [0.5 * (rng.next_signed() + 1.0), 0.5 * (rng.next_signed() + 1.0), 0.5 * (rng.next_signed() + 1.0)];
            for level in &l.levels {
                let s: f64 = corners(level, 2, u).iter().map(|c| c.1).sum();
                assert!((s - 1.0).abs() < 1e-12);
            }
        }
        // At a vertex only that vertex has weight.
        let c = corners(&l.levels[0], 2, [0.25, 0.5, 0.75]);
        let nz: Vec<_> = c.iter().filter(|c| c.1 > 1e-12).collect();
        assert_eq!(nz.len(), 1);
        assert_eq!(nz[0].0, l.levels[0].offset + vertex_index(&l.levels[0], [1, 2, 3]) * 2);
        // u = 1 stays in the last cell.
        let c = corners(&l.levels[0], 2, [1.0, 1.0, 1.0]);
        assert!(c.iter().any(|c| c.0 == l.levels[0].offset + vertex_index(&l.levels[0], [4, 4, 4]) * 2 && c.1 == 1.0));
    }

    #[test]
    fn encoding_gradient_matches_central_differences() {
        let cfg = FieldConfig {
            grid: HashGridConfig { levels: 4, features: 2, log2_table: 10, base_resolution: 3, max_resolution: 40 },
            ..Default::default()
        };
        let l = cfg.layout().unwrap();
        let mut rng = Lcg(8);
        let mut p: Vec<f64> = (0..l.param_floats).map(|_| rng.next_signed()).collect();
        let u = [0.31, 0.77, 0.52];
        let w: Vec<f64> = (0..8).map(|_| rng.next_signed()).collect();
        let f = |p: &[f64]| hash_encode(&l, p, u).iter().zip(&w).map(|(a, b)| a * b).sum::<f64>();
        let mut g = vec![0.0; p.len()];
        hash_encode_backward(&l, u, &w, &mut g);
        for i in (0..p.len()).filter(|&i| g[i] != 0.0).take(64) {
            let o = p[i];
            p[i] = o + 1e-6;
            let up = f(&p);
            p[i] = o - 1e-6;
            let down = f(&p);
            p[i] = o;
            assert!(((up - down) / 2e-6 - g[i]).abs() < 1e-8);
        }
    }

    #[test]
    fn spherical_harmonics_are_orthonormal_on_the_sphere() {
        // Monte-Carlo-free check: quadrature on a fine latitude-longitude grid.
        let (nt, np) = (200, 400);
        let mut gram = [[0.0f64; 16]; 16];
        for i in 0..nt {
            let th = (i as f64 + 0.5) * std::f64::consts::PI / nt as f64;
            for j in 0..np {
                let ph = (j as f64 + 0.5) * 2.0 * std::f64::consts::PI / np as f64;
                let d = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                let y = spherical_harmonics(d);
                let dw = th.sin() * (std::f64::consts::PI / nt as f64) * (2.0 * std::f64::consts::PI / np as f64);
                for a in 0..16 {
                    for b in 0..16 {
                        gram[a][b] += y[a] * y[b] * dw;
                    }
                }
            }
        }
        for a in 0..16 {
            for b in 0..16 {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((gram[a][b] - want).abs() < 1e-3, "<Y{a}, Y{b}> = {}", gram[a][b]);
            }
        }
    }
}
