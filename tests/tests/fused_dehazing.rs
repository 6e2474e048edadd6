//! Multi-view fused dehazing end to end: a street in dense fog (sigma_p 0.08 /m, visibility
//! 37 m), fitted with the defaults, dehazed by fusing every frame that sees each surface. The
//! fused frames must beat the per-pixel inversion, the dark channel prior and the foggy input
//! on the held-out frames, on the near pixels (with input depth) by a margin, and do no worse
//! than the per-pixel inversion on the far ones (the sky here; both lose to the input there, a
//! known failure of issue 11); the fitted airlight must be right (every inversion amplifies
//! its error by (1 - l) / l).

use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use scatternerf::gpu::ContextOptions;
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
    for (stem, std, views) in &eval.fused_confidence {
        assert!(std.is_finite() && *std > 0.0 && *views >= 2.0, "{stem}: std {std}, views {views}");
    }
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}
