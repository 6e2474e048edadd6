//! The GPU optimiser (grad_norm -> optim_schedule -> adam) against the f64 reference over
//! several steps: schedule with warm-up and decay, global-norm clipping, and steps with
//! non-finite gradients skipped, counted and harmless; and the scaled rate of a tail of the
//! parameters (a fitted scene's medium block); and a host-written schedule taking over the
//! decay mid-run (a fit's time budget), clamped at its end, and replacing the tail's rate
//! factor the step was recorded with (the medium's rate, known only with the frames).
//!
//! Tolerance: each step is a handful of f32 operations per parameter (relative error ~1e-6),
//! but m/sqrt(v) amplifies relative error where v is tiny; 1e-5 relative on the parameters
//! and 1e-4 on the state scalars is ~10x what we observe and far below a step's size (lr).

use scatternerf::gpu::{ContextOptions, Program};
use scatternerf::kernels::mlp_weight_grad::GradReduce;
use scatternerf::kernels::optim_schedule::Schedule;
use scatternerf::model::{Activation, MlpShape};
use scatternerf::network::{AdamConfig, LrTail};
use scatternerf::reference::adam::{self as ref_adam, AdamState};
use scatternerf::testing::{self, assert_close, Lcg, MlpFixture};

#[test]
fn adam_steps_match_the_reference_including_clipping_schedule_and_skips() {
    steps_match_the_reference(None, None);
}

#[test]
fn a_host_schedule_takes_over_the_decay_and_clamps_at_its_end() {
    steps_match_the_reference(None, Some(0.0));
}

#[test]
fn a_host_schedule_replaces_the_tails_recorded_rate_factor() {
    steps_match_the_reference(Some((0.61, 3.0)), Some(0.25));
    steps_match_the_reference(Some((0.3, 1.0)), Some(4.0));
}

#[test]
fn a_tail_of_the_parameters_steps_at_its_scaled_rate() {
    // A tail that starts mid-workgroup, at a rate far from 1 in both directions.
    steps_match_the_reference(Some((0.61, 0.25)), None);
    steps_match_the_reference(Some((0.3, 3.0)), None);
}

/// Seven steps on the GPU and in the reference; `tail`: the fraction of the parameters where
/// the tail starts and its recorded rate factor; `host_schedule`: from step 1 on, a host
/// schedule (progress 0.3 + 0.3 per applied step, so it clamps at 1 two steps later) with this
/// tail factor (0: the recorded one).
fn steps_match_the_reference(tail: Option<(f64, f32)>, host_schedule: Option<f32>) {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let cfg = AdamConfig {
        lr: 1e-2,
        lr_final: 1e-3,
        decay_steps: 4,
        warmup_steps: 2,
        max_grad_norm: 3.0,
        weight_decay: 0.01,
        eps: 1e-8,
        ..AdamConfig::default()
    };
    let shape = MlpShape { n_in: 8, width: 32, hidden: 2, n_out: 4, output: Activation::None };
    let mut fx = MlpFixture::new(&ctx, shape, 64, GradReduce::Partials, cfg).unwrap();
    let mut rng = Lcg(3);
    let p0 = fx.randomize_params(&mut rng).unwrap();
    let n = p0.len();
    let tail = match tail {
        Some((at, scale)) => LrTail { first: (at * n as f64) as u32 | 1, scale },
        None => LrTail::NONE,
    };
    let mut p_ref: Vec<f64> = p0.iter().map(|&v| f64::from(v)).collect();
    let mut st = AdamState::default();
    let mut prog = Program::record(&ctx, 8, false, |r| match tail {
        LrTail::NONE => fx.adam.record_step(r),
        t => fx.adam.record_step_of(r, n as u32, t),
    })
    .unwrap();
    let mut p_start = p_ref.clone();

    for step in 0..7 {
        // Steps 2 and 5 carry a NaN / an infinity; step 3 is large enough to be clipped.
        let mut g: Vec<f32> = (0..n).map(|_| (0.1 * rng.next_signed()) as f32).collect();
        if step == 3 {
            g.iter_mut().for_each(|v| *v *= 100.0);
        }
        if step == 2 {
            g[17] = f32::NAN;
        }
        if step == 5 {
            g[n - 1] = f32::INFINITY;
        }
        if let (Some(tail_lr_scale), 1) = (host_schedule, step) {
            let s = Schedule { base: st.step, p0: 0.3, dp: 0.3, on: 1, tail_lr_scale };
            if tail_lr_scale > 0.0 {
                // The travel below is measured under the schedule's factor alone.
                p_start = p_ref.clone();
            }
            fx.write_schedule(&s).unwrap();
            st.schedule = Some(s);
        }
        let dst = fx.arena.slice(fx.grads);
        fx.arena.upload_f32(fx.staging, dst, &g).unwrap();
        prog.run().unwrap();
        let g64: Vec<f64> = g.iter().map(|&v| f64::from(v)).collect();
        let out = ref_adam::step_with_tail(&cfg, &mut st, &mut p_ref, &g64, tail);

        let s = fx.download_state().unwrap();
        assert_eq!((s.step, s.skipped, s.skip_now == 1), (st.step, st.skipped, out.skipped), "step {step}");
        if !out.skipped {
            assert!((f64::from(s.lr) - out.lr).abs() <= 1e-4 * out.lr, "step {step}: lr {} vs {}", s.lr, out.lr);
            assert!(
                (f64::from(s.scale) - out.scale).abs() <= 1e-4 * out.scale,
                "step {step}: scale {} vs {}",
                s.scale,
                out.scale
            );
            assert!((f64::from(s.grad_norm) - out.grad_norm).abs() <= 1e-4 * out.grad_norm, "step {step}: norm");
        }
        if step == 3 {
            assert!(out.scale < 1.0, "the large step must be clipped");
        }
        if host_schedule.is_some() && step == 6 {
            // Steps 2 and 5 were skipped: step 6 is applied step 5, clamped at lr_final.
            assert!((out.lr - f64::from(cfg.lr_final)).abs() < 1e-9, "step {step}: lr {}", out.lr);
        }
        let p = fx.download_params_like(fx.params).unwrap();
        assert_close(&format!("params after step {step}"), &p, &p_ref, 1e-5, 1e-7);
        assert!(p.iter().all(|v| v.is_finite()), "step {step}: non-finite parameter");
        let cleared = fx.download_params_like(fx.grads).unwrap();
        assert!(cleared.iter().all(|&v| v == 0.0), "step {step}: gradients not cleared");
    }
    let m = fx.download_params_like(fx.adam_m).unwrap();
    assert_close("adam first moments", &m, &st.m, 1e-4, 1e-9);
    let v = fx.download_params_like(fx.adam_v).unwrap();
    assert_close("adam second moments", &v, &st.v, 1e-4, 1e-12);
    if tail != LrTail::NONE {
        // The tail's mean travel is its scale times the head's (the gradients are i.i.d.).
        let first = tail.first as usize;
        let travel = |r: std::ops::Range<usize>| {
            let len = r.len() as f64;
            r.map(|i| (p_ref[i] - p_start[i]).abs()).sum::<f64>() / len
        };
        let ratio = travel(first..n) / travel(0..first);
        let want = f64::from(host_schedule.filter(|s| *s > 0.0).unwrap_or(tail.scale));
        assert!((ratio / want - 1.0).abs() < 0.25, "tail travel ratio {ratio:.3}, scale {want}");
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn invalid_optimiser_settings_are_rejected() {
    for bad in [
        AdamConfig { lr: 0.0, ..AdamConfig::default() },
        AdamConfig { beta1: 1.0, ..AdamConfig::default() },
        AdamConfig { eps: f32::NAN, ..AdamConfig::default() },
        AdamConfig { max_grad_norm: -1.0, ..AdamConfig::default() },
    ] {
        assert!(bad.validate().is_err(), "{bad:?} accepted");
    }
    AdamConfig::default().validate().unwrap();
}
