//! End-to-end tests live in `tests/tests/`; this is what they share.

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::{Scene, Split};
use scatternerf::fit::FitConfig;
use scatternerf::model::{FieldConfig, HashGridConfig};

/// A fit sized for tests on lavapipe (a few seconds per 100 steps on 64x40 frames): a small
/// grid, `width`-wide MLPs, 256 rays of `samples` samples, the learning rate decaying over
/// `steps`.
pub fn short_fit(steps: u32, seed: u64, width: u32, samples: u32) -> FitConfig {
    FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 8, features: 2, log2_table: 14, base_resolution: 16, max_resolution: 256 },
            width,
            ..Default::default()
        },
        rays_per_step: 256,
        samples_per_ray: samples,
        steps,
        steps_per_submit: 10,
        seed,
        adam: scatternerf::network::AdamConfig { lr: 1e-2, lr_final: 1e-3, decay_steps: steps, ..Default::default() },
        ..Default::default()
    }
}

/// A generated 48x32 street of `frames` frames in homogeneous fog (0.06/m), `spacing` metres
/// apart, every frame a training frame: a clip as a stream delivers it.
pub fn street(frames: u32, spacing: f64, seed: u64) -> Scene {
    let mut s = synthetic::generate(&SyntheticConfig {
        width: 48,
        height: 32,
        frames,
        spacing,
        fog: FogModel::Homogeneous { sigma_p: 0.06 },
        test_every: 0,
        seed,
        ..Default::default()
    });
    s.frames.iter_mut().for_each(|f| f.split = Split::Train);
    s
}
