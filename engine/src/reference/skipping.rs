//! Empty-space skipping and early ray termination of a render (`render_skip.comp`): at which
//! of a ray's uniform samples the networks are evaluated. The samples go through in rounds of
//! consecutive samples. Before each round the ray adds the clear optical depth of the previous
//! round's samples (zero for the skipped ones); once its clear transmittance is below
//! exp(-[`STOP_TAU`]) nothing more of it is evaluated. Otherwise a sample is evaluated unless
//! the render grid (the max sigma_c over several probes of the sample's cell) bounds its
//! opacity sigma delta below [`SKIP_ALPHA`]. Skipped samples composite with zero clear density;
//! the medium is integrated over them as over any other sample.

/// Opacity (sigma_max x delta) below which a sample is skipped.
pub const SKIP_ALPHA: f64 = 1e-3;
/// Clear optical depth at which a ray stops: transmittance 1e-4.
pub const STOP_TAU: f64 = 9.210_340_371_976_184;

/// The rounds (first sample, samples) that `samples` samples per ray are split into: `rounds`
/// rounds of equal length but the last.
pub fn rounds(samples: u32, rounds: u32) -> Vec<(u32, u32)> {
    let per = samples.div_ceil(rounds.clamp(1, samples.max(1)));
    (0..samples).step_by(per.max(1) as usize).map(|first| (first, per.min(samples - first))).collect()
}

/// Whether a sample whose grid cell holds `grid_sigma` and whose segment is `delta` long is
/// evaluated (a grid value that is not a number is).
pub fn occupied(grid_sigma: f64, delta: f64) -> bool {
    let alpha = grid_sigma * delta;
    alpha.is_nan() || alpha >= SKIP_ALPHA
}

/// Which samples of one ray are evaluated, given each sample's grid value, segment length and
/// the clear density the network would give it (read only where evaluated), over `rounds`.
pub fn evaluated(grid_sigma: &[f64], delta: &[f64], sigma: &[f64], rounds: &[(u32, u32)]) -> Vec<bool> {
    let mut out = vec![false; grid_sigma.len()];
    let mut tau = 0.0;
    let mut previous: Option<(u32, u32)> = None;
    for &(first, count) in rounds {
        if let Some((pf, pc)) = previous {
            for i in pf as usize..(pf + pc) as usize {
                if out[i] {
                    tau += sigma[i] * delta[i];
                }
            }
        }
        let alive = tau.is_nan() || tau <= STOP_TAU;
        for i in first as usize..(first + count) as usize {
            out[i] = alive && occupied(grid_sigma[i], delta[i]);
        }
        previous = Some((first, count));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_tile_the_samples() {
        assert_eq!(rounds(48, 8), (0..8).map(|k| (6 * k, 6)).collect::<Vec<_>>());
        assert_eq!(rounds(10, 4), vec![(0, 3), (3, 3), (6, 3), (9, 1)]);
        assert_eq!(rounds(3, 8), vec![(0, 1), (1, 1), (2, 1)]);
        assert_eq!(rounds(5, 1), vec![(0, 5)]);
    }

    #[test]
    fn empty_cells_are_skipped_and_opaque_rays_stop() {
        let r = rounds(6, 3);
        // Empty air, then a surface in round 1 that stops the ray: round 2 is not evaluated.
        let grid = [0.0, 1e-5, 5.0, 5.0, 5.0, 5.0];
        let delta = [1.0; 6];
        let sigma = [0.0, 0.0, 5.0, 5.0, 9.0, 9.0];
        assert_eq!(evaluated(&grid, &delta, &sigma, &r), vec![false, false, true, true, false, false]);
        // A thinner surface lets the ray go on.
        let sigma = [0.0, 0.0, 1.0, 1.0, 9.0, 9.0];
        assert_eq!(evaluated(&grid, &delta, &sigma, &r), vec![false, false, true, true, true, true]);
        // A grid cell that is not a number is evaluated.
        assert!(occupied(f64::NAN, 1.0) && !occupied(1e-4, 1.0) && occupied(1e-3, 1.0));
    }
}
