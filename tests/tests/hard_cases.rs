//! Fits on hard inputs, asserting finite results, a quality floor and the right limits: extreme
//! fog (far objects invisible: low transmission reported, and the far field dehazed no worse
//! than the input), saturated and black pixels, depth with holes and non-finite values (masked),
//! non-finite pixels (an error naming the frame), a single frame, duplicated frames, scenes in
//! millimetres and in kilometres (the fog comes back in the input's units), and a learning rate
//! high enough to diverge (non-finite steps skipped and counted, parameters never poisoned).

use scatternerf::data::image::RgbImage;
use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::{Scene, Split};
use scatternerf::fit::gpu_scene::Capacity;
use scatternerf::fit::run::{initialise, train};
use scatternerf::fit::{fit, fog_estimate, Control, FitConfig, GpuScene};
use scatternerf::gpu::ContextOptions;
use scatternerf::metrics::psnr;
use scatternerf::render::fused::dehaze_rendered;
use scatternerf::render::{dehaze_observed, render_frame, OBSERVATION_TAU};
use scatternerf::testing;

fn quick(steps: u32) -> FitConfig {
    scatternerf_tests::short_fit(steps, 1, 16, 24)
}

fn street(fog: FogModel) -> Scene {
    synthetic::generate(&SyntheticConfig { width: 48, height: 32, frames: 6, fog, ..Default::default() })
}

/// The mean colour of `img` everywhere: the best a fit that learned nothing could render.
fn flat(img: &RgbImage) -> RgbImage {
    let n = img.pixels() as f32;
    let mean = [0, 1, 2].map(|c| img.data.iter().skip(c).step_by(3).sum::<f32>() / n);
    RgbImage { width: img.width, height: img.height, data: (0..img.data.len()).map(|i| mean[i % 3]).collect() }
}

/// Fits and checks that everything the fit produced is finite and that it learned the frames:
/// the foggy re-render of the first frames beats their flat mean colour by 2 dB (37% less
/// squared error). Returns the fitted sigma_p.
fn fit_finite(scene: &Scene, config: &FitConfig) -> f64 {
    let ctx = testing::context(ContextOptions::default()).expect("checked by the caller");
    let fitted = fit(&ctx, scene, config, &mut |p| {
        assert!(p.loss.is_finite() || p.skipped > 0, "non-finite loss at step {} with nothing skipped", p.step);
        Control::Continue
    })
    .unwrap();
    let mut gpu = fitted.gpu;
    let params = gpu.params().unwrap();
    assert!(params.iter().all(|v| v.is_finite()), "non-finite parameters");
    for (i, f) in scene.frames.iter().enumerate().take(2) {
        let r = render_frame(&mut gpu, f, i, 1.0).unwrap();
        assert!(r.foggy.is_finite() && r.clear.is_finite(), "frame {i}: non-finite render");
        assert!(r.depth.iter().chain(&r.transmission).all(|v| v.is_finite()), "frame {i}: depth or transmission");
        let (fitted, constant) = (psnr(&r.foggy, &f.image), psnr(&flat(&f.image), &f.image));
        eprintln!("frame {i}: foggy re-render {fitted:.2} dB, flat mean colour {constant:.2} dB");
        assert!(
            fitted > constant + 2.0,
            "frame {i}: the fit ({fitted:.2} dB) did not learn the frame (flat {constant:.2} dB)"
        );
    }
    let sigma = fog_estimate(&gpu.layout, &params, config.color_space).sigma_p;
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
    sigma
}

/// Extreme fog (sigma_p 0.3, visibility 10 m) fitted for 150 steps, measured on frame 0's far
/// field (beyond 30 m): mean reported transmission, and the squared error against the clear
/// frame of the dehazed frame, the fitted clear render and the foggy input.
struct FarField {
    transmission: f64,
    dehazed_mse: f32,
    per_pixel_mse: f32,
    render_mse: f32,
    input_mse: f32,
}

fn extreme_fog_far_field() -> Option<FarField> {
    let ctx = testing::context(ContextOptions::default())?;
    let scene = street(FogModel::Homogeneous { sigma_p: 0.3 });
    let config = quick(150);
    let fitted = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap();
    let mut gpu = fitted.gpu;
    let params = gpu.params().unwrap();
    let fog = fog_estimate(&gpu.layout, &params, config.color_space);
    let f = &scene.frames[0];
    let r = render_frame(&mut gpu, f, 0, 1.0).unwrap();
    let (truth, clear) = (f.depth.as_ref().unwrap(), f.clear.as_ref().unwrap());
    let far: Vec<usize> = (0..truth.len()).filter(|&i| truth[i] > 30.0).collect();
    assert!(!far.is_empty());
    let per_pixel = dehaze_observed(&f.image, &r, fog.airlight, config.color_space, OBSERVATION_TAU);
    let renders: Vec<_> =
        scene.frames.iter().enumerate().map(|(i, g)| render_frame(&mut gpu, g, i, 1.0).unwrap()).collect();
    let fused = dehaze_rendered(&mut gpu, &scene.frames, &renders, &[0]).unwrap().remove(0);
    let d = fused.image;
    assert!(d.is_finite() && per_pixel.is_finite() && r.foggy.is_finite());
    let mse = |img: &RgbImage| {
        far.iter()
            .map(|&i| (0..3).map(|c| (img.data[i * 3 + c] - clear.data[i * 3 + c]).powi(2)).sum::<f32>())
            .sum::<f32>()
            / (3 * far.len()) as f32
    };
    let out = FarField {
        transmission: far.iter().map(|&i| f64::from(r.transmission[i])).sum::<f64>() / far.len() as f64,
        dehazed_mse: mse(&d),
        per_pixel_mse: mse(&per_pixel),
        render_mse: mse(&r.clear),
        input_mse: mse(&f.image),
    };
    let hidden = far.iter().filter(|&&i| r.transmission[i] < 0.01).count();
    eprintln!(
        "extreme fog: sigma_p {:.3} (truth 0.3); beyond 30 m: mean transmission {:.4}, {hidden} of {} pixels below 1%; MSE vs clear: dehazed (fused, {}) {:.5}, per pixel {:.5}, fitted render {:.5}, input {:.5}",
        fog.sigma_p,
        out.transmission,
        far.len(),
        fused.method.text(),
        out.dehazed_mse,
        out.per_pixel_mse,
        out.render_mse,
        out.input_mse
    );
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
    Some(out)
}

#[test]
fn extreme_fog_reports_low_transmission_beyond_the_visibility() {
    // (The dehazed far field was once claimed to be the fitted render alone below 1%
    // transmission; no far pixel is reported that opaque, as the fitted surfaces there sit
    // nearer than the truth, so that claim was vacuous. It is measured and printed instead.)
    let Some(far) = extreme_fog_far_field() else { return };
    let t = far.transmission;
    assert!(t < 0.05, "transmission beyond 30 m is {t}: the fog there must be reported as opaque");
}

/// Issue 11: in extreme fog the far field (beyond 30 m, transmission 1e-4 at the measured
/// depth) dehazed through the fitted fog (MSE 0.196 against the clear frame on 2026-12-16;
/// per pixel 0.137 on 2026-12-24), the fitted clear render (0.134) and the fused output that
/// was the render there (0.134) were all worse than the unprocessed input (0.129). The fused
/// output now shrinks toward the observation where it departs from it by no more than its own
/// noise (`reference::fusion::shrink_to_observation`: 0.12899), and the observation it returns
/// is the input's own value, not the kernel's 8-bit copy (0.12859, the input's). Equal up to
/// the float rounding of that copy's round trip (1e-4 relative allows it).
#[test]
fn extreme_fog_far_field_dehazes_no_worse_than_the_input() {
    let Some(far) = extreme_fog_far_field() else { return };
    assert!(far.dehazed_mse <= far.input_mse * (1.0 + 1e-4), "dehazed {} vs input {}", far.dehazed_mse, far.input_mse);
}

#[test]
fn saturated_and_black_pixels_fit_finitely_and_learn_the_frames() {
    if testing::context(ContextOptions::default()).is_none() {
        return;
    }
    let mut scene = street(FogModel::Homogeneous { sigma_p: 0.04 });
    for f in &mut scene.frames {
        let n = f.image.data.len();
        f.image.data[..n / 6].iter_mut().for_each(|v| *v = 1.0);
        f.image.data[n - n / 6..].iter_mut().for_each(|v| *v = 0.0);
    }
    fit_finite(&scene, &quick(60));
}

#[test]
fn depth_holes_and_non_finite_depth_are_masked() {
    if testing::context(ContextOptions::default()).is_none() {
        return;
    }
    let mut scene = street(FogModel::Homogeneous { sigma_p: 0.04 });
    for f in &mut scene.frames {
        for (i, z) in f.depth.as_mut().unwrap().iter_mut().enumerate() {
            match i % 4 {
                0 => *z = 0.0,
                1 if i % 8 == 1 => *z = f32::NAN,
                1 => *z = f32::INFINITY,
                _ => {}
            }
        }
    }
    let sigma = fit_finite(&scene, &quick(60));
    assert!((sigma - 0.04).abs() < 0.3 * 0.04, "sigma_p {sigma} with half the depth missing");
}

#[test]
fn non_finite_pixels_are_an_error_naming_the_frame() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let mut scene = street(FogModel::Homogeneous { sigma_p: 0.04 });
    scene.frames[2].image.data[7] = f32::NAN;
    let stem = scene.frames[2].stem.clone();
    let err = fit(&ctx, &scene, &quick(10), &mut |_| Control::Continue).err().expect("NaN pixel accepted").to_string();
    assert!(err.contains(&stem) && err.contains("finite"), "{err}");
}

#[test]
fn a_single_frame_and_duplicated_frames_fit_finitely_and_learn_the_frames() {
    if testing::context(ContextOptions::default()).is_none() {
        return;
    }
    let base = street(FogModel::Homogeneous { sigma_p: 0.04 });
    let mut single = base.clone();
    single.frames.truncate(1);
    single.frames[0].split = Split::Train;
    fit_finite(&single, &quick(30));
    let mut doubled = base.clone();
    let copies: Vec<_> = base
        .frames
        .iter()
        .map(|f| {
            let mut g = f.clone();
            g.stem.push_str("_copy");
            g
        })
        .collect();
    doubled.frames.extend(copies);
    fit_finite(&doubled, &quick(30));
}

/// The same street in other units: positions and depth times `s`, so the fog is 0.04 / s.
fn rescaled(s: f64) -> Scene {
    let mut scene = street(FogModel::Homogeneous { sigma_p: 0.04 });
    for f in &mut scene.frames {
        for r in 0..3 {
            f.pose[r][3] *= s;
        }
        for z in f.depth.as_mut().unwrap() {
            *z = (f64::from(*z) * s) as f32;
        }
    }
    if let Some(t) = scene.fog_truth.as_mut() {
        t.sigma_p /= s;
    }
    scene
}

#[test]
fn millimetre_and_kilometre_scenes_recover_the_fog_in_their_units() {
    if testing::context(ContextOptions::default()).is_none() {
        return;
    }
    for (units, s) in [("millimetres", 1000.0), ("kilometres", 0.001)] {
        let scene = rescaled(s);
        let truth = scene.fog_truth.as_ref().unwrap().sigma_p;
        let sigma = fit_finite(&scene, &quick(60));
        eprintln!("{units}: sigma_p {sigma:.6e} per unit, truth {truth:.6e}");
        assert!((sigma - truth).abs() < 0.3 * truth, "{units}: sigma_p {sigma} vs {truth}");
    }
}

#[test]
fn a_diverging_learning_rate_is_skipped_and_reported_not_propagated() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = street(FogModel::Homogeneous { sigma_p: 0.04 });
    let mut config = quick(40);
    // Adam moves each parameter by about lr per step: 1e15 overflows the MLPs after one step.
    config.adam.lr = 1e15;
    config.adam.lr_final = 1e15;
    config.adam.max_grad_norm = 1e30;
    let mut gpu = GpuScene::create(&ctx, Capacity::of(&scene), &config).unwrap();
    initialise(&mut gpu, &scene).unwrap();
    let e = train(&mut gpu, config.steps, 0.0, None, &mut |_| Control::Continue).expect_err("lr 1e15 must diverge");
    let e = e.to_string();
    eprintln!("lr 1e15: {e}");
    assert!(e.contains("non-finite") && e.contains("diverged") && e.contains("learning rate"), "{e}");
    let params = gpu.params().unwrap();
    assert!(params.iter().all(|v| v.is_finite()), "a skipped step leaked into the parameters");
    let snap = gpu.snapshot().unwrap();
    let state = scatternerf::kernels::optim_schedule::State::from_bytes(&snap.state);
    assert!(state.skipped >= 20, "{} steps skipped and counted", state.skipped);
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}
