//! The engine's one fitting session, as the command line, the C ABI and the bench use it: the
//! `auto` medium on ground fog (the field model, chosen and fitted), cleared sampling end to
//! end, a fit continued across calls, the call-order errors, and the learning rate decayed over
//! a time budget (one call's or the configured one's over calls).

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::{Scene, Split};
use scatternerf::fit::gpu_scene::{budget_progress, BUDGET_HOLD};
use scatternerf::fit::{BudgetPolicy, Control, FitConfig, LrSchedule, Medium, Session, Target};
use scatternerf::gpu::ContextOptions;
use scatternerf::metrics::psnr;
use scatternerf::model::MediumKind;
use scatternerf::render::{dehaze_observed, OBSERVATION_TAU};
use scatternerf::testing;
use scatternerf::Error;

fn scene(fog: FogModel) -> Scene {
    synthetic::generate(&SyntheticConfig { width: 64, height: 40, frames: 8, fog, ..Default::default() })
}

/// Mean PSNR against the clear frames of the held-out frames dehazed through the fitted fog,
/// and of the foggy input.
fn dehazed_and_input(s: &mut Session) -> (f64, f64) {
    let fog = s.fog().unwrap();
    let test: Vec<usize> = (0..s.scene().frames.len()).filter(|&i| s.scene().frames[i].split == Split::Test).collect();
    assert!(!test.is_empty());
    let (mut d, mut input) = (0.0, 0.0);
    for &i in &test {
        let r = s.render_frame(i, 1.0).unwrap();
        let f = &s.scene().frames[i];
        let clear = f.clear.as_ref().unwrap();
        d += psnr(&dehaze_observed(&f.image, &r, fog.airlight, s.config().color_space, OBSERVATION_TAU), clear);
        input += psnr(&f.image, clear);
    }
    (d / test.len() as f64, input / test.len() as f64)
}

#[test]
fn auto_chooses_and_fits_the_field_medium_on_ground_fog() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let fog = FogModel::Height { sigma_p: 0.15, height_scale: 3.0 };
    let config = scatternerf_tests::short_fit(200, 3, 32, 32);
    let mut s = Session::from_scene(&ctx, scene(fog), &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
    let end = s.fit(Some(200), 0.0, &mut |_| Control::Continue).unwrap();
    assert_eq!(end.last.step, 200);
    assert_eq!(s.config().field.medium, MediumKind::Field, "{}", s.medium_reason());
    assert!(s.medium_reason().contains("spatially varying"), "{}", s.medium_reason());
    let (dehazed, input) = dehazed_and_input(&mut s);
    eprintln!("ground fog, field medium: dehazed {dehazed:.2} dB vs input {input:.2} dB");
    assert!(dehazed > input + 1.0, "dehazed {dehazed:.2} dB vs input {input:.2} dB");
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn cleared_sampling_fits_and_dehazes_end_to_end() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let config =
        FitConfig { cleared_sampling: true, occupancy_warmup: 50, ..scatternerf_tests::short_fit(200, 4, 32, 32) };
    let fixed = Medium::Fixed(MediumKind::Homogeneous);
    let mut s =
        Session::from_scene(&ctx, scene(FogModel::Homogeneous { sigma_p: 0.04 }), &config, fixed, BudgetPolicy::Exact)
            .unwrap();
    s.fit(Some(200), 0.0, &mut |_| Control::Continue).unwrap();
    let (dehazed, input) = dehazed_and_input(&mut s);
    let occupancy = s.gpu().snapshot().unwrap().occupancy;
    eprintln!("cleared sampling: dehazed {dehazed:.2} dB vs input {input:.2} dB");
    assert!(occupancy.iter().any(|&v| v > 0.0), "the occupancy grid was never filled");
    assert!(dehazed > input + 1.0, "dehazed {dehazed:.2} dB vs input {input:.2} dB");
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_fit_continues_from_where_it_stopped_and_call_order_mistakes_are_state_errors() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let config = scatternerf_tests::short_fit(100, 5, 16, 16);
    let street = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let fixed = Medium::Fixed(MediumKind::Homogeneous);
    let mut s = Session::from_scene(&ctx, street.clone(), &config, fixed, BudgetPolicy::Exact).unwrap();
    let f = &street.frames[0];
    let mut sink = |_| {};
    let e = s.render(Target::Frame(0), 1.0, &mut sink).unwrap_err();
    assert!(matches!(e, Error::State(_)), "render before a fit: {e}");
    assert!(matches!(s.fog().unwrap_err(), Error::State(_)));
    assert!(matches!(s.save().unwrap_err(), Error::State(_)));
    let first = s.fit(Some(60), 0.0, &mut |_| Control::Continue).unwrap();
    // The second call starts from the first one's state: its first submit's loss is close to
    // the last one before (a restart from scratch would begin near the initial loss).
    let mut losses = Vec::new();
    let second = s
        .fit(Some(40), 0.0, &mut |p| {
            losses.push(p.loss);
            Control::Continue
        })
        .unwrap();
    assert_eq!((first.last.step, second.last.step), (60, 100));
    eprintln!("last loss {} of the first call, first loss {} of the second", first.last.loss, losses[0]);
    assert!(losses[0] < 2.0 * first.last.loss, "{} after {}", losses[0], first.last.loss);
    // New frames make the next fit prepare again (medium choice, priors, parameters).
    let mut more =
        Session::create(&ctx, scatternerf::fit::gpu_scene::Capacity::of(&street), &config, fixed, BudgetPolicy::Exact)
            .unwrap();
    let e = more.fit(Some(10), 0.0, &mut |_| Control::Continue).unwrap_err();
    assert!(matches!(e, Error::Data { .. }), "a fit without frames: {e}");
    for fr in &street.frames {
        more.add_frame(fr.clone()).unwrap();
    }
    let e = more.add_frame(f.clone()).unwrap_err();
    assert!(e.to_string().contains("full"), "{e}");
    more.fit(Some(10), 0.0, &mut |_| Control::Continue).unwrap();
    // A loaded scene renders but takes no frames and no fit.
    let saved = s.save().unwrap();
    let mut loaded = Session::load(&ctx, &saved, &[]).unwrap();
    assert!(matches!(loaded.add_frame(f.clone()).unwrap_err(), Error::State(_)));
    assert!(matches!(loaded.fit(Some(1), 0.0, &mut |_| Control::Continue).unwrap_err(), Error::State(_)));
    let mut n = 0;
    loaded.render(Target::Camera(&f.intrinsics, &f.pose), 1.0, &mut |_| n += 1).unwrap();
    assert_eq!(n, f.image.pixels());
    drop((s, more, loaded));
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn frames_added_after_a_fit_join_it_and_render_without_refitting() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let config = scatternerf_tests::short_fit(200, 7, 16, 16);
    let street = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let cap = scatternerf::fit::gpu_scene::Capacity::of(&street);
    let fixed = Medium::Fixed(MediumKind::Homogeneous);
    let mut s = Session::create(&ctx, cap, &config, fixed, BudgetPolicy::Exact).unwrap();
    for f in &street.frames[..6] {
        s.add_frame(f.clone()).unwrap();
    }
    let first = s.fit(Some(80), 0.0, &mut |_| Control::Continue).unwrap();
    let (norm, fog) = (s.gpu().normalization(), s.fog().unwrap());
    for f in &street.frames[6..] {
        s.add_frame(f.clone()).unwrap();
    }
    // The new frames render, and dehaze (fused with every frame's), before any refit.
    let mut rendered = 0;
    s.render(Target::Frame(7), 1.0, &mut |_| rendered += 1).unwrap();
    assert_eq!(rendered, street.frames[7].image.pixels());
    let (mut dehazed, mut finite) = (0, true);
    let method = s
        .dehaze(7, &mut |_, c| {
            dehazed += 1;
            finite &= c.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v));
        })
        .unwrap();
    assert!(dehazed == rendered && finite && method.fuses(), "{dehazed} pixels, {method}");
    assert_eq!(s.gpu().normalization(), norm, "joining frames moved the fit's coordinates");
    assert_eq!(s.fog().unwrap(), fog, "joining frames changed the fitted fog");
    assert_eq!(s.steps_done(), 80, "joining frames reset the optimiser");
    // The next fit continues: its first loss is near the last one, not the initial one.
    let mut losses = Vec::new();
    s.fit(Some(20), 0.0, &mut |p| {
        losses.push(p.loss);
        Control::Continue
    })
    .unwrap();
    eprintln!("last loss before the frames joined {}, first after {}", first.last.loss, losses[0]);
    assert!(losses[0] < 2.0 * first.last.loss, "{} after {}", losses[0], first.last.loss);
    assert_eq!(s.steps_done(), 100);
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_session_created_before_its_frames_moves_a_measured_fog_as_slowly_as_one_made_from_them() {
    // The medium's learning rate depends on whether the frames carry measured depth, which a
    // session created from a capacity (the C ABI's) learns only as the frames arrive.
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let config = scatternerf_tests::short_fit(200, 7, 16, 16);
    let fixed = Medium::Fixed(MediumKind::Homogeneous);
    let with_depth = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let mut without = with_depth.clone();
    without.frames.iter_mut().for_each(|f| f.depth = None);
    let (w, h) = (with_depth.frames[0].image.width, with_depth.frames[0].image.height);
    let mut scales = Vec::new();
    for street in [&with_depth, &without] {
        let cap = scatternerf::fit::gpu_scene::Capacity::frames_of(street.frames.len() as u32, w, h);
        let mut s = Session::create(&ctx, cap, &config, fixed, BudgetPolicy::Exact).unwrap();
        for f in &street.frames {
            s.add_frame(f.clone()).unwrap();
        }
        s.prepare().unwrap();
        let created = s.gpu().medium_lr_scale_now();
        let mut made = Session::from_scene(&ctx, street.clone(), &config, fixed, BudgetPolicy::Exact).unwrap();
        made.prepare().unwrap();
        assert_eq!(created, made.gpu().medium_lr_scale_now());
        scales.push(created);
    }
    assert_eq!(scales, [scatternerf::fit::config::AUTO_MEDIUM_LR_SCALE, 1.0]);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_clear_capture_without_depth_gets_no_fog_and_dehazing_returns_the_input() {
    // Cameras only (most dashcams): no multi-view estimate, so no evidence of fog, so no medium,
    // and the dehazed frames are the input within 8-bit noise (once a fog assumed rather than
    // measured made them worse than the input).
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let mut street = scene(FogModel::None);
    street.frames.iter_mut().for_each(|f| f.depth = None);
    let config = scatternerf_tests::short_fit(60, 8, 16, 16);
    let mut s = Session::from_scene(&ctx, street, &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
    s.fit(Some(60), 0.0, &mut |_| Control::Continue).unwrap();
    assert_eq!(s.config().field.medium, MediumKind::None, "{}", s.medium_reason());
    let fog = s.fog().unwrap();
    assert!(fog.sigma_p == 0.0 && fog.visibility.is_infinite());
    for i in 0..s.scene().frames.len() {
        if s.scene().frames[i].split != Split::Test {
            continue;
        }
        let r = s.render_frame(i, 1.0).unwrap();
        let f = &s.scene().frames[i];
        let d = dehaze_observed(&f.image, &r, fog.airlight, s.config().color_space, OBSERVATION_TAU);
        let (to_input, rerender) = (psnr(&d, &f.image), psnr(&r.foggy, &f.image));
        eprintln!("clear capture, no depth, frame {i}: dehazed vs input {to_input:.1} dB; held-out re-render {rerender:.2} dB");
        assert!(to_input > 40.0, "frame {i}: the dehazed frame departs from the input ({to_input:.1} dB)");
    }
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_clear_street_without_depth_is_not_read_as_fog() {
    // With the default capacity the warm-up measures a false fog in clear air (0.005-0.007/unit
    // on the generated streets, 0.12-0.18 across the scene); read as depth and dehazed through,
    // clear frames lost 4-19 dB (docs/bench/clear_air_no_depth_2026-12-24.md). The gate and the
    // haze check keep them as they are; sensor noise as the bench has it.
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let cfg = SyntheticConfig { fog: FogModel::None, seed: 2, ..Default::default() };
    let mut street = synthetic::generate(&cfg);
    synthetic::add_sensor_noise(&mut street, 0.01, 2);
    street.frames.iter_mut().for_each(|f| f.depth = None);
    let config = FitConfig { steps: 30, ..FitConfig::default() };
    let mut s = Session::from_scene(&ctx, street, &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
    s.fit(Some(30), 0.0, &mut |_| Control::Continue).unwrap();
    eprintln!("clear street, no depth: {}", s.medium_reason());
    assert_eq!(s.config().field.medium, MediumKind::None, "{}", s.medium_reason());
    assert!(s.medium_reason().contains("returned as they are"), "{}", s.medium_reason());
    let (eval, _) = scatternerf::report::evaluate(&mut s).unwrap();
    let (d, i) = (eval.dehazed.unwrap(), eval.foggy_input.unwrap());
    assert!((d.psnr - i.psnr).abs() < 0.01 && (d.ssim - i.ssim).abs() < 1e-4, "dehazed {d:?} vs input {i:?}");
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_foggy_clip_without_depth_reads_its_depth_from_the_haze_and_dehazes_better_than_its_input() {
    // Cameras only, in fog: the warm-up's fitted depth measures the fog (multi-view), the haze
    // read at that fog gives every frame a depth (dark channel), and the fit continues from the
    // warm-up's geometry with its medium started at that fog, training on that depth; each frame
    // is dehazed per pixel through the fitted fog and geometry. (Dehazed through the warm-up's geometry alone, frames came out worse than the
    // input, so they were once returned as they are.)
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    // Light fog too (0.29 across the street): below optical depth 0.5 it was once not read.
    for (sigma, seed) in [(0.015, 2), (0.04, 3), (0.08, 5)] {
        let cfg = SyntheticConfig { fog: FogModel::Homogeneous { sigma_p: sigma }, seed, ..Default::default() };
        let mut street = synthetic::generate(&cfg);
        street.frames.iter_mut().for_each(|f| f.depth = None);
        let config = FitConfig { steps: 60, ..FitConfig::default() };
        let mut s = Session::from_scene(&ctx, street, &config, Medium::Auto, BudgetPolicy::Exact).unwrap();
        let end = s.fit(Some(60), 0.0, &mut |_| Control::Continue).unwrap();
        assert_eq!(s.config().field.medium, MediumKind::Homogeneous, "{}", s.medium_reason());
        assert!(s.medium_reason().contains("read from the haze"), "{}", s.medium_reason());
        assert!(s.scene().frames.iter().all(|f| f.depth.as_ref().is_some_and(|d| d.iter().any(|&z| z > 0.0))));
        let measured = s.outcome(end).unwrap().sigma_multiview.expect("a fog measured on the warm-up's geometry");
        eprintln!("no depth, sigma_p {sigma}: measured {measured:.4} ({})", s.medium_reason());
        assert!((measured - sigma).abs() < 0.25 * sigma, "measured {measured} for {sigma}");
        let (eval, _) = scatternerf::report::evaluate(&mut s).unwrap();
        let (d, i) = (eval.dehazed.unwrap(), eval.foggy_input.unwrap());
        eprintln!(
            "no depth, sigma_p {sigma}: dehazed {d:?}, input {i:?}, dcp {:?}, guided dcp {:?}",
            eval.dcp_baseline, eval.dcp_guided
        );
        assert!(d.psnr > i.psnr + 1.0 && d.ssim > i.ssim, "dehazed {d:?} vs input {i:?}");
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn a_fit_started_from_a_wrong_fog_measures_it_after_the_warm_up() {
    // The photometric gradient alone leaves sigma_p where it starts (0.02 -> 0.0195 and 0.08 ->
    // 0.085 on a 0.04 street in 30 s, README): a fit that did not start from the data's
    // measurement measures the fog on the geometry of its warm-up and continues from there.
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    // Seed 5 is fitted in calls of 25 steps, as a streaming caller would: the same warm-up and
    // hold span the calls.
    for (seed, start, chunk) in [(3, 0.02, 180), (5, 0.08, 25)] {
        let cfg = SyntheticConfig { fog: FogModel::Homogeneous { sigma_p: 0.04 }, seed, ..Default::default() };
        let street = synthetic::generate(&cfg);
        // 60 steps of warm-up, 60 held at the measurement, 60 free.
        let config = FitConfig { sigma_p_init: Some(start), steps: 180, ..FitConfig::default() };
        let fixed = Medium::Fixed(MediumKind::Homogeneous);
        let mut s = Session::from_scene(&ctx, street, &config, fixed, BudgetPolicy::Exact).unwrap();
        let mut end = s.fit(Some(chunk), 0.0, &mut |_| Control::Continue).unwrap();
        while end.last.step < 180 {
            end = s.fit(Some(chunk.min(180 - end.last.step)), 0.0, &mut |_| Control::Continue).unwrap();
        }
        let outcome = s.outcome(end).unwrap();
        let fitted = s.fog().unwrap().sigma_p;
        eprintln!(
            "seed {seed} in calls of {chunk}: started at {start}, measured {:?}, fitted {fitted:.4}",
            outcome.sigma_remeasured
        );
        assert_eq!(outcome.steps, 180, "the budget holds across the measurement");
        assert!(s.medium_reason().contains("measured on the geometry"), "{}", s.medium_reason());
        assert!((fitted - 0.04).abs() < 0.1 * 0.04, "seed {seed}: started at {start}, ended at {fitted}");
    }
    testing::assert_no_validation_messages(&ctx);
}

/// How far the learning rate has decayed (0: `lr`, 1: `lr_final`) at the last applied step,
/// and the steps applied.
fn lr_progress(s: &mut Session) -> (f64, u32) {
    let state = scatternerf::kernels::optim_schedule::State::from_bytes(&s.gpu().snapshot().unwrap().state);
    let adam = s.config().adam;
    let ratio = f64::from(adam.lr_final) / f64::from(adam.lr);
    ((f64::from(state.lr) / f64::from(adam.lr)).ln() / ratio.ln(), state.step)
}

#[test]
fn a_timed_fit_decays_its_learning_rate_over_its_budget_and_a_later_call_does_not_raise_it() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    // At the configured pace (10000 steps) the rate would barely move in these budgets.
    let base = scatternerf_tests::short_fit(10_000, 5, 16, 16);
    let street = scene(FogModel::Homogeneous { sigma_p: 0.04 });
    let fixed = Medium::Fixed(MediumKind::Homogeneous);
    let fit = |s: &mut Session, seconds: f64| s.fit(None, seconds, &mut |_| Control::Continue).unwrap();
    // The last submit of a budget starts less than a submit (well under a second here) before
    // its end, and is planned to reach the end's rate.
    let near_the_end = budget_progress(0.9);

    // One call of 6 s ends at (nearly) the final rate.
    let mut s = Session::from_scene(&ctx, street.clone(), &base, fixed, BudgetPolicy::Exact).unwrap();
    fit(&mut s, 6.0);
    let (p, steps) = lr_progress(&mut s);
    eprintln!("one 6 s call: {steps} steps, decay progress {p:.3} (the step pace: {:.3})", f64::from(steps) / 1e4);
    assert!(p > near_the_end && p <= 1.0 + 1e-4, "decay progress {p:.3} after a 6 s fit of {steps} steps");
    assert!(f64::from(steps) / 1e4 < 0.1, "{steps} steps: the test needs a pace that would not decay");
    // A later call (its own budget starts at the initial rate) continues from there, never up.
    fit(&mut s, 1.5);
    let (again, _) = lr_progress(&mut s);
    assert!(again >= p - 1e-4, "a second call raised the rate: progress {p:.3} -> {again:.3}");

    // A configured budget is the whole fit's: two calls of 4 s share 8 s, so the first ends
    // still at the initial rate (half the budget, within the hold) and the second decays.
    let config = FitConfig { time_limit_s: 8.0, ..base };
    let mut s = Session::from_scene(&ctx, street.clone(), &config, fixed, BudgetPolicy::Exact).unwrap();
    fit(&mut s, 4.0);
    let (half, steps) = lr_progress(&mut s);
    fit(&mut s, 4.0);
    let (whole, all) = lr_progress(&mut s);
    eprintln!("8 s configured, two 4 s calls: progress {half:.3} at {steps} steps, {whole:.3} at {all}");
    assert!(BUDGET_HOLD > 0.55 && half.abs() < 1e-4, "progress {half:.3} halfway through a configured 8 s budget");
    assert!(whole > near_the_end, "progress {whole:.3} at the end of a configured 8 s budget");

    // The step schedule keeps the configured pace whatever the budget.
    let steps_lr = FitConfig { lr_schedule: LrSchedule::Steps, ..base };
    let mut s = Session::from_scene(&ctx, street, &steps_lr, fixed, BudgetPolicy::Exact).unwrap();
    fit(&mut s, 3.0);
    let (p, steps) = lr_progress(&mut s);
    let pace = f64::from(steps - 1) / 1e4;
    assert!((p - pace).abs() < 1e-3, "progress {p:.4} after {steps} steps at the step pace ({pace:.4})");
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}
