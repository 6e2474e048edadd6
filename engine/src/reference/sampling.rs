//! Cleared sampling (ScatterNeRF Sec. 3.4), the spec of `sample_rays` with an occupancy grid:
//! where along a ray the samples go, from the clear-scene density alone.
//!
//! The ray's range [near, far] is cut into `candidates` segments uniform in the contracted
//! distance s = g(t) (g(t) = t / R inside the radius, 2 - R / t beyond). Each candidate gets the
//! clear-scene weight w_j = T_j (1 - exp(-tau_j)) from the occupancy grid's sigma_c at its
//! midpoint (T_j: clear transmittance before it), tau_j = min(sigma_j dt_j, cap) with the cap
//! one optical depth per grid cell's length (a cell spans 4 / res of g), so that the weight of a
//! cell the coarse grid marks dense spreads over the cell, where the surface is, instead of
//! piling up at its entry. These are the weights of the clear scene, never of the fog, so a
//! foggy ray still spends its samples on surfaces. The weights are normalised and
//! mixed with a uniform floor, w'_j = (1 - FLOOR) w_j / W + FLOOR / candidates (all uniform when
//! W = 0: an empty grid reproduces the uniform sampler), and the `samples` segment boundaries
//! are the quantiles i / samples of the piecewise-linear CDF of w' over s. The segments still
//! tile [near, far] with metric lengths, so every stretch of the medium is integrated exactly
//! (homogeneous fog) however few samples an empty stretch gets.

/// Share of the samples spread uniformly whatever the grid says: keeps every stretch of the
/// ray observed while the grid is wrong (early in a fit) and where it misses thin structure.
pub const FLOOR: f64 = 0.2;

/// An occupancy grid: `res`^3 cells over the contracted cube [0, 1]^3, x fastest, holding
/// sigma_c per scene unit.
#[derive(Debug, Clone)]
pub struct Occupancy<'a> {
    /// Cells per axis.
    pub res: u32,
    /// sigma_c per cell.
    pub sigma: &'a [f32],
}

impl Occupancy<'_> {
    /// sigma_c of the cell holding contracted point `q`.
    pub fn at(&self, q: [f64; 3]) -> f64 {
        let g = self.res as usize;
        let c = q.map(|v| ((v * g as f64).floor().max(0.0) as usize).min(g - 1));
        f64::from(self.sigma[(c[2] * g + c[1]) * g + c[0]])
    }
}

/// The sampler's normalisation (as `sample_rays` pushes it).
#[derive(Debug, Clone, Copy)]
pub struct Range {
    /// First distance.
    pub near: f64,
    /// Last distance.
    pub far: f64,
    /// Contraction radius.
    pub radius: f64,
    /// Contraction centre.
    pub centre: [f64; 3],
}

impl Range {
    fn g(&self, t: f64) -> f64 {
        if t <= self.radius {
            t / self.radius
        } else {
            2.0 - self.radius / t
        }
    }

    /// Distance at fraction `s` of the contracted range.
    pub fn t_of(&self, s: f64) -> f64 {
        let g = self.g(self.near) + s * (self.g(self.far) - self.g(self.near));
        if g <= 1.0 {
            g * self.radius
        } else {
            self.radius / (2.0 - g)
        }
    }
}

/// Boundaries (fractions s of the contracted range, `samples + 1` of them from 0 to 1) of the
/// samples of a ray from `origin` along unit `dir`.
pub fn boundaries(
    occ: &Occupancy<'_>,
    range: &Range,
    origin: [f64; 3],
    dir: [f64; 3],
    samples: usize,
    candidates: usize,
) -> Vec<f64> {
    let mut w = Vec::with_capacity(candidates);
    let mut trans = 1.0;
    let cap = (range.g(range.far) - range.g(range.near)) / candidates as f64 * f64::from(occ.res) / 4.0;
    for j in 0..candidates {
        let (t0, t1) = (range.t_of(j as f64 / candidates as f64), range.t_of((j + 1) as f64 / candidates as f64));
        let tm = 0.5 * (t0 + t1);
        let q = super::field::contract([0, 1, 2].map(|a| origin[a] + tm * dir[a]), range.centre, range.radius);
        let alpha = 1.0 - (-(occ.at(q) * (t1 - t0)).min(cap)).exp();
        w.push(trans * alpha);
        trans *= 1.0 - alpha;
    }
    let total: f64 = w.iter().sum();
    let m = candidates as f64;
    let w: Vec<f64> =
        w.iter().map(|v| if total > 0.0 { (1.0 - FLOOR) * v / total + FLOOR / m } else { 1.0 / m }).collect();
    let mut out = vec![0.0];
    let mut acc = 0.0;
    let mut i = 1;
    for (j, wj) in w.iter().enumerate() {
        while i < samples && acc + wj >= i as f64 / samples as f64 {
            out.push((j as f64 + (i as f64 / samples as f64 - acc) / wj) / m);
            i += 1;
        }
        acc += wj;
    }
    while out.len() < samples {
        out.push(1.0);
    }
    out.push(1.0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn range() -> Range {
        Range { near: 0.2, far: 400.0, radius: 20.0, centre: [0.0; 3] }
    }

    #[test]
    fn an_empty_grid_gives_the_uniform_sampler() {
        let sigma = vec![0.0f32; 8 * 8 * 8];
        let occ = Occupancy { res: 8, sigma: &sigma };
        let b = boundaries(&occ, &range(), [0.0; 3], [0.0, 0.0, -1.0], 16, 64);
        assert_eq!(b.len(), 17);
        for (i, s) in b.iter().enumerate() {
            assert!((s - i as f64 / 16.0).abs() < 1e-12, "{i}: {s}");
        }
    }

    #[test]
    fn samples_gather_at_the_first_surface_and_not_behind_it() {
        // A wall at contracted z in [0.3, 0.35) (12 m to 16 m ahead): dense; all else empty.
        let res = 20usize;
        let mut sigma = vec![0.0f32; res * res * res];
        for z in 6..7 {
            for y in 0..res {
                for x in 0..res {
                    sigma[(z * res + y) * res + x] = 50.0;
                }
            }
        }
        let occ = Occupancy { res: res as u32, sigma: &sigma };
        let r = range();
        let b = boundaries(&occ, &r, [0.0; 3], [0.0, 0.0, -1.0], 32, 128);
        assert!(b.windows(2).all(|w| w[1] >= w[0]), "monotone");
        let ts: Vec<f64> = b.iter().map(|s| r.t_of(*s)).collect();
        let wall = ts.windows(2).filter(|w| w[0] >= 11.9 && w[1] <= 16.1).count();
        assert!(wall >= 20, "{wall} of 32 segments at the wall: {ts:?}");
        // The uniform floor keeps 20% of the samples spread along the whole ray.
        let behind = ts.windows(2).filter(|w| w[0] > 16.0).count();
        assert!((2..=8).contains(&behind), "{behind} segments behind the wall");
        assert!((ts[0] - r.near).abs() < 1e-9 && (ts[32] - r.far).abs() < 1e-6);
    }
}
