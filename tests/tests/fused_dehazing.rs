//! Multi-view fused dehazing end to end: a street in dense fog (sigma_p 0.08 /m, visibility
//! 37 m), fitted with the defaults, dehazed by fusing every frame that sees each surface. The
//! fused frames must beat the per-pixel inversion, the dark channel prior and the foggy input
//! on the held-out frames, on the near pixels (with input depth) by a margin; on the far ones
//! (the sky here, pure airlight in a homogeneous fog) they must keep the observation, which
//! the per-pixel inversion loses to; the fitted airlight must be right (every inversion
//! amplifies its error by (1 - l) / l).

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use scatternerf::gpu::ContextOptions;
use scatternerf::render::fused::MIN_OPTICAL_DEPTH_REL;
use scatternerf::report::evaluate;
use scatternerf::testing;

#[test]
fn fused_dehazing_beats_the_per_pixel_inversion_and_dcp_in_dense_fog() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig {
        fog: FogModel::Homogeneous { sigma_p: 0.08 },
        seed: 4,
        ..Default::default()
    });
    let config = FitConfig { steps: 150, ..FitConfig::default() };
    let mut s = Session::from_scene(&ctx, scene, &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
    s.fit(Some(150), 0.0, &mut |_| Control::Continue).unwrap();
    let (eval, _) = evaluate(&mut s).unwrap();
    let q = |o: Option<scatternerf::report::Quality>| o.unwrap().psnr;
    let (fused, per_pixel, dcp, input) =
        (q(eval.dehazed), q(eval.dehazed_per_pixel), q(eval.dcp_baseline), q(eval.foggy_input));
    let nf = |name: &str| eval.near_far.iter().find(|n| n.output == name).unwrap().clone();
    let (f, p, d, i) = (nf("fused"), nf("per_pixel"), nf("dcp"), nf("input"));
    eprintln!(
        "dense fog: fused {fused:.2} dB (near {:.2} far {:.2}), per pixel {per_pixel:.2} ({:.2} / {:.2}), DCP {dcp:.2} ({:.2} / {:.2}), input {input:.2} ({:.2} / {:.2}); airlight error {:.4}; {}",
        f.near.unwrap(), f.far.unwrap(), p.near.unwrap(), p.far.unwrap(), d.near.unwrap(), d.far.unwrap(),
        i.near.unwrap(), i.far.unwrap(), eval.airlight_error.unwrap(), eval.dehazed_method
    );
    assert!(eval.dehazed_method.starts_with("fused"), "{}", eval.dehazed_method);
    assert!(eval.airlight_error.unwrap() < 0.01, "airlight error {:?}", eval.airlight_error);
    assert!(fused > per_pixel + 1.0 && fused > dcp + 1.0 && fused > input + 3.0, "fused {fused:.2} dB");
    assert!(f.near.unwrap() > p.near.unwrap() + 2.0 && f.near.unwrap() > d.near.unwrap() + 2.0);
    assert!(f.far.unwrap() > p.far.unwrap() - 0.5, "far: fused {:?} vs per pixel {:?}", f.far, p.far);
    assert!(f.far.unwrap() > i.far.unwrap() - 0.1, "far: fused {:?} vs input {:?}", f.far, i.far);
    for (stem, std, views) in &eval.fused_confidence {
        assert!(std.is_finite() && *std > 0.0 && *views >= 2.0, "{stem}: std {std}, views {views}");
    }
    // The fog measured on the fused pairs lies within three of its stated standard errors (at
    // least the fusion's 1% floor) and 5% of the truth (measured: 0.0816, 2.0% off, stated
    // 2.2%: the airlight's 0.0018 error, read as fog by the far, dim pairs).
    let fog = s.gpu().calibration().and_then(|c| c.fog).expect("the fog is measured on the fused pairs");
    let err = (fog.sigma_p / 0.08 - 1.0).abs();
    assert!(err < 3.0 * fog.rel_std.max(MIN_OPTICAL_DEPTH_REL) && err < 0.05, "{fog:?}");
    // The evaluation reports that error beside the fitted medium's.
    let reported = eval.sigma_p_error_measured.expect("the measured fog's error is reported");
    assert!((reported - err).abs() < 1e-9, "reported {reported} vs {err}");
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

/// In light fog with sensor noise (0.01, 8-bit frames) the single observation is already
/// clean, and views misregistered by a fraction of a pixel are worse than it: the fusion must
/// weigh them by the noise the data shows, not by what the fit could not explain. The scales
/// are measured ([`scatternerf::reference::fusion::calibrate`]): the pixel noise lies near the
/// noise added, well below the fit's residual, and the fused near pixels come out far above the
/// per-pixel inversion (`bench dehaze`'s light street after 30 s: fused 28.3-28.6 dB with the
/// residual as the noise, 34.7-36.3 with the measured scales, per pixel 27.7-28.1; here, after
/// 100 steps, 31.9 vs 24.0). The fog is measured on the same pairs and the fusion inverts
/// through it (here that cost 0.65 dB on the near pixels: 32.58 through the fitted fog with a
/// stated 10%, the engine of 2026-12-22 before; the measurement is 1.8% off on this street).
#[test]
fn the_fusion_measures_its_noise_and_trusts_clean_observations_in_light_fog() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let mut scene = synthetic::generate(&SyntheticConfig {
        fog: FogModel::Homogeneous { sigma_p: 0.015 },
        seed: 5,
        ..Default::default()
    });
    synthetic::add_sensor_noise(&mut scene, 0.01, 5);
    let config = FitConfig { steps: 100, ..FitConfig::default() };
    let mut s = Session::from_scene(&ctx, scene, &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
    s.fit(Some(100), 0.0, &mut |_| Control::Continue).unwrap();
    let (eval, _) = evaluate(&mut s).unwrap();
    let c = s.gpu().calibration().expect("a street with depth is calibrated");
    let residual = s.gpu().observation_std(None).unwrap();
    let nf = |name: &str| eval.near_far.iter().find(|n| n.output == name).unwrap().clone();
    let (f, p) = (nf("fused").near.unwrap(), nf("per_pixel").near.unwrap());
    eprintln!("light fog: {c:?}, fit residual {residual:.4}; near pixels fused {f:.2} dB, per pixel {p:.2}");
    assert!(c.observation > 0.004 && c.observation < 0.016, "{c:?}");
    assert!(c.observation < 0.5 * residual, "{c:?} vs residual {residual}");
    assert!(c.misregistration < 2.0 && c.render > c.observation, "{c:?}");
    assert!(f > p + 3.0, "fused near {f:.2} dB vs per pixel {p:.2}");
    // The fog is measured on the fused pairs too, and it is the one the fusion inverts through.
    let fog = c.fog.expect("a homogeneous medium's fog is measured");
    let (fusion, _) = scatternerf::render::fused::fusion(s.gpu(), None).unwrap();
    eprintln!("measured fog {fog:?}, fitted {:.5}", s.gpu().fog().unwrap().sigma_p);
    // (Measured: 0.01526, 1.8% off, stated 0.9%; the fitted one 2.7% off.)
    let err = (fog.sigma_p / 0.015 - 1.0).abs();
    assert!(err < 3.0 * fog.rel_std.max(MIN_OPTICAL_DEPTH_REL) && err < 0.05 && fog.rel_std < 0.03, "{fog:?}");
    assert_eq!(fusion.sigma_p, Some(fog.sigma_p));
    assert!(
        (fusion.noise.optical_depth_rel - fog.rel_std.max(MIN_OPTICAL_DEPTH_REL)).abs() < 1e-12,
        "{:?}",
        fusion.noise
    );
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

/// A dehaze re-renders only the frames whose surfaces are older than `surface_max_age` steps
/// (and the dehazed frame's clear render when it is not of the current step); at 0, every frame
/// after every fit. Counted in renders of a whole camera.
#[test]
fn a_dehaze_re_renders_only_the_surfaces_older_than_the_age_limit() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let clip = scatternerf_tests::street(6, 0.5, 3);
    let mut counts = Vec::new();
    for age in [0u32, 25] {
        let config = FitConfig { surface_max_age: age, ..scatternerf_tests::short_fit(100, 1, 16, 24) };
        let homogeneous = Medium::Fixed(scatternerf::model::MediumKind::Homogeneous);
        let mut s = Session::from_scene(&ctx, clip.clone(), &config, homogeneous, BudgetPolicy::Exact).unwrap();
        let fit_and_dehaze = |s: &mut Session, steps: u32, frame: usize| {
            s.fit(Some(steps), 0.0, &mut |_| Control::Continue).unwrap();
            let before = s.gpu().renders();
            let mut dehazed = s.frame(frame).unwrap().image.clone();
            s.dehaze(frame, &mut |i, c| dehazed.data[3 * i..3 * i + 3].copy_from_slice(&c)).unwrap();
            let f = s.frame(frame).unwrap();
            let clear = f.clear.as_ref().unwrap();
            let (d, input) = (scatternerf::metrics::psnr(&dehazed, clear), scatternerf::metrics::psnr(&f.image, clear));
            assert!(d > input + 1.0, "age {age}, frame {frame}: dehazed {d:.2} dB, input {input:.2} dB");
            s.gpu().renders() - before
        };
        // Fits to steps 60, 70, 80, 90, each followed by a dehaze of frame 5, 5, 4, 4.
        let c: Vec<u64> =
            [(60, 5), (10, 5), (10, 4), (10, 4)].iter().map(|&(n, f)| fit_and_dehaze(&mut s, n, f)).collect();
        eprintln!("surface_max_age {age}: renders per dehaze {c:?}");
        counts.push(c);
    }
    // The dehazed frame is rendered last, so that its clear render is the current one.
    assert_eq!(counts[0], [6, 6, 6, 6], "at age 0 every frame is rendered after every fit");
    // Age 25: all six at step 60; at 70 and 80 only the dehazed frame's clear render; at 90
    // frames 0-3 (rendered at 60) and frame 4's clear render (of step 80).
    assert_eq!(counts[1], [6, 1, 1, 5], "at age 25");
    testing::assert_no_validation_messages(&ctx);
}

/// A caller that renders every frame and then dehazes each puts the kept render back
/// (`GpuScene::restore_target`) instead of rendering the frame a second time: no render during
/// the dehazing, the same frames as with the second render; a stale render is refused.
#[test]
fn dehazing_from_kept_renders_needs_no_second_render_and_gives_the_same_frames() {
    use scatternerf::render::{fused, render_frame};
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let clip = scatternerf_tests::street(6, 0.5, 5);
    let config = scatternerf_tests::short_fit(40, 1, 16, 24);
    let homogeneous = Medium::Fixed(scatternerf::model::MediumKind::Homogeneous);
    let mut s = Session::from_scene(&ctx, clip, &config, homogeneous, BudgetPolicy::Exact).unwrap();
    s.fit(Some(40), 0.0, &mut |_| Control::Continue).unwrap();
    let (gpu, scene) = s.parts_mut();
    let renders: Vec<_> = scene.frames.iter().enumerate().map(|(i, f)| render_frame(gpu, f, i, 1.0).unwrap()).collect();
    let targets: Vec<usize> = (0..scene.frames.len()).collect();
    let before = gpu.renders();
    let kept = fused::dehaze_rendered(gpu, &scene.frames, &renders, &targets).unwrap();
    assert_eq!(gpu.renders(), before, "no render while dehazing from kept renders");
    // The same frames through a second render of each.
    let (fusion, method) = fused::fusion(gpu, Some(0)).unwrap();
    for (&t, k) in targets.iter().zip(&kept) {
        let again = fused::dehaze_frame(gpu, &scene.frames[t], t, &fusion, method).unwrap();
        let worst = k.image.data.iter().zip(&again.image.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "frame {t}: kept and re-rendered dehazes differ by {worst}");
    }
    assert!(gpu.renders() >= before + 5, "the second way renders again");
    // After a step the kept render is stale, and refused.
    s.fit(Some(1), 0.0, &mut |_| Control::Continue).unwrap();
    let (gpu, _) = s.parts_mut();
    let r = &renders[0];
    let err = gpu.restore_target(0, &vec![0.0; r.transmission.len() * 3], &r.transmission).unwrap_err();
    assert!(matches!(err, scatternerf::Error::State(_)), "{err}");
    testing::assert_no_validation_messages(&ctx);
}
