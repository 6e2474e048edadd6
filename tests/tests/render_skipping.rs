//! Rendering with empty-space skipping and early ray termination (the default) gives the
//! images that evaluating the networks at every sample gives: on fitted streets (homogeneous
//! and `field` media) at fog scales 0, 1 and 3, and on the same fields made empty (every
//! sample skipped, the medium alone rendered) and opaque (every ray stopped after its first
//! round).

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::fit::{fit, Control, GpuScene};
use scatternerf::metrics::psnr;
use scatternerf::model::MediumKind;
use scatternerf::render::{render_frame, FrameRender};
use scatternerf::testing;
use scatternerf_tests::short_fit;

/// Largest difference relative to the value (floored at `floor`).
fn rel(a: &[f32], b: &[f32], floor: f32) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / x.abs().max(floor)).fold(0.0, f32::max)
}

/// Renders frame `i` both ways; returns both and the fraction of samples the skipping render
/// evaluated.
fn both(gpu: &mut GpuScene, scene: &scatternerf::data::Scene, i: usize, k: f32) -> (FrameRender, FrameRender, f64) {
    gpu.set_skipping(false);
    let full = render_frame(gpu, &scene.frames[i], i, k).unwrap();
    gpu.set_skipping(true);
    let (e0, _) = gpu.render_samples();
    let skip = render_frame(gpu, &scene.frames[i], i, k).unwrap();
    let (e1, _) = gpu.render_samples();
    let pixels = scene.frames[i].image.pixels() as u64;
    (full, skip, (e1 - e0) as f64 / (pixels * u64::from(gpu.config.samples_per_ray)) as f64)
}

fn assert_same(what: &str, full: &FrameRender, skip: &FrameRender, psnr_min: f64) {
    let (pf, pc) = (psnr(&full.foggy, &skip.foggy), psnr(&full.clear, &skip.clear));
    let (d, t, o) = (
        rel(&full.depth, &skip.depth, 1e-2),
        rel(&full.transmission, &skip.transmission, 1e-2),
        rel(&full.opacity, &skip.opacity, 1e-2),
    );
    eprintln!("{what}: foggy {pf:.1} dB, clear {pc:.1} dB, depth {d:.1e}, transmission {t:.1e}, opacity {o:.1e}");
    assert!(pf > psnr_min && pc > psnr_min, "{what}: foggy {pf:.1} dB, clear {pc:.1} dB from every sample's render");
    assert!(d < 5e-3 && t < 5e-3 && o < 5e-3, "{what}: depth {d}, transmission {t}, opacity {o} apart");
    assert!(skip.foggy.is_finite() && skip.depth.iter().all(|v| v.is_finite()), "{what}: not finite");
}

#[test]
fn skipping_renders_what_every_sample_renders() {
    let Some(ctx) = testing::context(Default::default()) else { return };
    for (seed, medium) in [(3, MediumKind::Homogeneous), (4, MediumKind::Field)] {
        let scene = synthetic::generate(&SyntheticConfig {
            width: 64,
            height: 40,
            frames: 6,
            fog: FogModel::Homogeneous { sigma_p: 0.04 },
            seed,
            ..Default::default()
        });
        let mut config = short_fit(150, seed, 32, 32);
        config.field.medium = medium;
        let mut gpu = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap().gpu;
        for i in [0, 2] {
            for k in [0.0, 1.0, 3.0] {
                let (full, skip, evaluated) = both(&mut gpu, &scene, i, k);
                assert!(evaluated <= 1.0);
                assert_same(
                    &format!("seed {seed} {medium:?} frame {i} fog x{k} ({evaluated:.3} evaluated)"),
                    &full,
                    &skip,
                    70.0,
                );
            }
        }
        // The same field made empty, then opaque, through the density network's output bias.
        let params = gpu.params().unwrap();
        let layout = gpu.layout.clone();
        let last = layout.density.layers.last().unwrap();
        let bias = (layout.density_offset + last.bias_offset) as usize;
        for (name, b, most) in [("empty", -40.0f32, 0.0), ("opaque", 12.0, 0.2)] {
            let mut p = params.clone();
            p[bias] = b;
            gpu.set_params(&p, gpu.airlight_prior()).unwrap();
            let (full, skip, evaluated) = both(&mut gpu, &scene, 1, 1.0);
            assert_same(&format!("seed {seed} {medium:?} {name} ({evaluated:.3} evaluated)"), &full, &skip, 70.0);
            assert!(evaluated <= most, "{name}: {evaluated} of the samples evaluated, at most {most} expected");
        }
    }
    testing::assert_no_validation_messages(&ctx);
}
