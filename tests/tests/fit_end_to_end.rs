//! Short fits of the built-in synthetic street on lavapipe, through the same entry points the
//! command line uses, with asserted quality floors. Sized to run in well under a minute each
//! (64x40 frames, 256 rays x 32 samples per step); the floors are what such a short fit must
//! reach, far below what the demo reaches, and each would fail if a piece were broken (no fog
//! learned, medium collapsed, dehazing making things worse, NaN), and a restart of the medium
//! alone keeps the clear scene.

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::Split;
use scatternerf::fit::{fit, fog_estimate, Control, FitConfig};
use scatternerf::gpu::ContextOptions;
use scatternerf::metrics::psnr;
use scatternerf::render::render_frame;
use scatternerf::testing;

fn small_fit(steps: u32, seed: u64) -> FitConfig {
    scatternerf_tests::short_fit(steps, seed, 32, 32)
}

fn scene(fog: FogModel) -> scatternerf::data::Scene {
    synthetic::generate(&SyntheticConfig { width: 64, height: 40, frames: 8, fog, ..Default::default() })
}

#[test]
fn homogeneous_fog_is_recovered_and_dehazing_beats_the_foggy_input() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let fog = FogModel::Homogeneous { sigma_p: 0.04 };
    let scene = scene(fog);
    let config = small_fit(200, 1);
    let mut first_loss = None;
    let mut events = 0;
    let fitted = fit(&ctx, &scene, &config, &mut |p| {
        first_loss.get_or_insert(p.loss);
        events += 1;
        assert!(p.loss.is_finite(), "non-finite loss at step {}", p.step);
        Control::Continue
    })
    .unwrap();
    let mut gpu = fitted.gpu;
    assert_eq!(fitted.outcome.steps, 200);
    assert_eq!(events, 20, "one progress event per submit");
    assert!(
        fitted.outcome.last.loss < first_loss.unwrap() / 3.0,
        "loss {} -> {}",
        first_loss.unwrap(),
        fitted.outcome.last.loss
    );
    let params = gpu.params().unwrap();
    assert!(params.iter().all(|v| v.is_finite()));
    let est = fog_estimate(&gpu.layout, &params, config.color_space);
    assert_eq!(gpu.fog().unwrap(), est, "the medium block read alone gives the fog of all the parameters");
    let truth = scene.fog_truth.clone().unwrap();
    assert!((est.sigma_p - truth.sigma_p).abs() < 0.3 * truth.sigma_p, "sigma_p {} vs {}", est.sigma_p, truth.sigma_p);
    for c in 0..3 {
        assert!(
            (est.airlight[c] - truth.airlight[c]).abs() < 0.1,
            "airlight {:?} vs {:?}",
            est.airlight,
            truth.airlight
        );
    }
    let (mut dehazed, mut input, mut foggy) = (0.0, 0.0, 0.0);
    let test: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].split == Split::Test).collect();
    assert!(!test.is_empty());
    for &i in &test {
        let f = &scene.frames[i];
        let r = render_frame(&mut gpu, f, i, 1.0).unwrap();
        assert!(r.clear.is_finite() && r.foggy.is_finite());
        assert!(r.transmission.iter().all(|t| (0.0..=1.0 + 1e-5).contains(t)));
        let clear = f.clear.as_ref().unwrap();
        dehazed += psnr(&r.clear, clear);
        input += psnr(&f.image, clear);
        foggy += psnr(&r.foggy, &f.image);
    }
    let n = test.len() as f64;
    let (dehazed, input, foggy) = (dehazed / n, input / n, foggy / n);
    eprintln!(
        "short fit: foggy re-render {foggy:.2} dB, dehazed {dehazed:.2} dB vs input {input:.2} dB, sigma_p {}",
        est.sigma_p
    );
    assert!(foggy > 20.0, "foggy re-render of held-out views {foggy:.2} dB");
    assert!(
        dehazed > input + 1.0,
        "dehazed {dehazed:.2} dB is not closer to the clear frames than the input {input:.2} dB"
    );
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_clear_scene_learns_almost_no_fog() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = scene(FogModel::None);
    let config = small_fit(200, 2);
    let fitted = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap();
    let mut gpu = fitted.gpu;
    let params = gpu.params().unwrap();
    let est = fog_estimate(&gpu.layout, &params, config.color_space);
    eprintln!("clear scene: sigma_p init {} -> {}", fitted.outcome.sigma_init, est.sigma_p);
    // Visibility above 300 m where the scene is 60 m deep: no fog to speak of.
    assert!(est.sigma_p < 0.01, "sigma_p {} on a clear scene", est.sigma_p);
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn cancellation_stops_after_the_current_submit() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let config = small_fit(1000, 3);
    let fitted =
        fit(&ctx, &scene, &config, &mut |p| if p.step >= 20 { Control::Cancel } else { Control::Continue }).unwrap();
    assert!(fitted.outcome.cancelled);
    assert_eq!(fitted.outcome.steps, 20);
}

/// Fog recovered by a fit, as (sigma_p relative error, largest airlight channel error).
fn fog_errors(scene: &scatternerf::data::Scene, config: &FitConfig) -> (f64, f64) {
    let ctx = testing::context(ContextOptions::default()).expect("checked by the caller");
    let fitted = fit(&ctx, scene, config, &mut |_| Control::Continue).unwrap();
    let mut gpu = fitted.gpu;
    let params = gpu.params().unwrap();
    let est = fog_estimate(&gpu.layout, &params, config.color_space);
    let t = scene.fog_truth.clone().unwrap();
    let a = (0..3).map(|c| (est.airlight[c] - t.airlight[c]).abs()).fold(0.0, f64::max);
    ((est.sigma_p - t.sigma_p).abs() / t.sigma_p, a)
}

#[test]
fn each_compositing_space_recovers_the_fog_of_data_made_that_way() {
    if testing::context(ContextOptions::default()).is_none() {
        return;
    }
    use scatternerf::data::color::ColorSpace;
    for cs in [ColorSpace::Linear, ColorSpace::Display] {
        let fog = FogModel::Homogeneous { sigma_p: 0.05 };
        let scene = synthetic::generate(&SyntheticConfig {
            width: 64,
            height: 40,
            frames: 8,
            fog,
            color_space: cs,
            ..Default::default()
        });
        let config = FitConfig { color_space: cs, ..small_fit(100, 4) };
        let (s, a) = fog_errors(&scene, &config);
        eprintln!("{cs:?}: sigma_p error {:.1}%, airlight error {a:.3}", 100.0 * s);
        assert!(s < 0.2 && a < 0.08, "{cs:?} data fitted in {cs:?}: sigma_p error {s}, airlight error {a}");
    }
}

#[test]
fn the_physical_airlight_weighting_recovers_the_airlight_better_than_the_printed_one() {
    if testing::context(ContextOptions::default()).is_none() {
        return;
    }
    use scatternerf::reference::render::{AirlightWeighting, LossConfig};
    let scene = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let mut errors = Vec::new();
    for w in [AirlightWeighting::Physical, AirlightWeighting::Printed] {
        // A strong airlight term, so that its target decides where c_p goes.
        let loss = LossConfig { airlight: 1.0, airlight_weighting: w, ..LossConfig::default() };
        let (_, a) = fog_errors(&scene, &FitConfig { loss, ..small_fit(100, 5) });
        eprintln!("{w:?}: airlight error {a:.4}");
        errors.push(a);
    }
    assert!(errors[0] < errors[1], "physical {} vs printed {}", errors[0], errors[1]);
}

/// A clip whose depth is read from its haze continues from its warm-up
/// (`fit::run::restart_medium`): the clear scene's parameters are kept bit for bit, the medium
/// starts again from the priors and the optimiser anew, while `start_from_priors` starts the
/// clear scene over.
#[test]
fn restarting_the_medium_keeps_the_clear_scene_and_starts_the_fog_again() {
    use scatternerf::fit::run::{restart_medium, start_from_priors, Priors};
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let fitted = fit(&ctx, &scene, &small_fit(20, 2), &mut |_| Control::Continue).unwrap();
    let mut gpu = fitted.gpu;
    let before = gpu.params().unwrap();
    let m = gpu.layout.medium_offset as usize;
    let priors = Priors::of(&scene, gpu.config.color_space);
    let init = restart_medium(&mut gpu, &priors).unwrap();
    let after = gpu.params().unwrap();
    assert_eq!(before[..m], after[..m], "the clear scene's parameters changed");
    assert_eq!(gpu.steps_done(), 0, "the optimiser did not start anew");
    let fog = fog_estimate(&gpu.layout, &after, gpu.config.color_space).sigma_p;
    assert!((fog / init.sigma_init - 1.0).abs() < 1e-4, "the fog {fog} did not start at {}", init.sigma_init);
    // The fit had moved the fog away from its start: the restart is seen.
    let fitted_fog = fog_estimate(&gpu.layout, &before, gpu.config.color_space).sigma_p;
    assert!((fitted_fog / init.sigma_init - 1.0).abs() > 1e-4, "the fit left the fog at its start: {fitted_fog}");
    start_from_priors(&mut gpu, &priors).unwrap();
    let fresh = gpu.params().unwrap();
    assert!(before[..m] != fresh[..m], "start_from_priors kept the clear scene");
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}

/// A clip whose depth was read from its haze is returned as it is until the fit on that depth
/// has run `HAZE_DEPTH_MIN_STEPS` since its restart (a budget the warm-up nearly fills left 10
/// steps, and frames dehazed through them came out below the input), and fused through the
/// fitted surfaces from then on.
#[test]
fn frames_whose_depth_was_read_from_the_haze_wait_for_the_fit_on_it() {
    use scatternerf::fit::run::{train, HazeReading};
    use scatternerf::reference::fusion::Mode;
    use scatternerf::render::fused::{self, HAZE_DEPTH_MIN_STEPS};
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let short = HAZE_DEPTH_MIN_STEPS - 10;
    let mut gpu = fit(&ctx, &scene, &small_fit(short, 2), &mut |_| Control::Continue).unwrap().gpu;
    let (f, _) = fused::fusion(&mut gpu, None).unwrap();
    assert_eq!(f.mode, Mode::Fused, "with the sensor's depth the frames are fused");
    gpu.depth_from_haze = Some(HazeReading { sigma_p: 0.04, airlight: [0.8; 3] });
    let (f, method) = fused::fusion(&mut gpu, None).unwrap();
    assert_eq!((f.mode, method), (Mode::AsIs, fused::DehazeMethod::HazeDepthUnfitted), "after {short} steps");
    assert!(method.returns_frames_as_is());
    assert!(gpu.steps_done() < HAZE_DEPTH_MIN_STEPS);
    train(&mut gpu, HAZE_DEPTH_MIN_STEPS, 0.0, None, &mut |_| Control::Continue).unwrap();
    assert!(gpu.steps_done() >= HAZE_DEPTH_MIN_STEPS);
    let (f, method) = fused::fusion(&mut gpu, None).unwrap();
    assert_eq!((f.mode, method), (Mode::Fused, fused::DehazeMethod::HazeDepth), "after {HAZE_DEPTH_MIN_STEPS} steps");
    assert!(f.fitted_surfaces && method.fuses(), "the fitted surfaces are fused, not the depth read");
    // Where the pairs on those surfaces measure a height fog, which the reading assumed away,
    // the frames stay per pixel.
    use scatternerf::reference::fusion::{Calibration, MeasuredFog};
    use scatternerf::reference::height_fog::HeightProfile;
    let profile = HeightProfile { up: [0.0, 1.0, 0.0], base: 0.0, scale: 3.0 };
    let fog = MeasuredFog {
        sigma_p: 0.1,
        rel_std: 0.05,
        pairs: 3000,
        profile: Some(profile),
        gain_over_render: Some(10.0),
        airlight: [0.8; 3],
        airlight_std: 0.001,
    };
    let c = Calibration {
        observation: 0.01,
        render: 0.03,
        misregistration: 0.3,
        pairs: 3000,
        pixels: 1000,
        fog: Some(fog),
    };
    gpu.set_calibration(Some(c));
    let (f, method) = fused::fusion(&mut gpu, None).unwrap();
    assert_eq!((f.mode, method), (Mode::PerPixel, fused::DehazeMethod::HazeDepthHeightFog));
    assert!(!f.fitted_surfaces && !method.fuses());
    gpu.set_calibration(Some(Calibration { fog: Some(MeasuredFog { profile: None, ..fog }), ..c }));
    let (f, method) = fused::fusion(&mut gpu, None).unwrap();
    assert_eq!((f.mode, method, f.sigma_p), (Mode::Fused, fused::DehazeMethod::HazeDepth, Some(0.1)), "homogeneous");
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}
