//! The deterministic mode: two fits with one seed, one input and one device give the same
//! parameters and renders, bit for bit, with the homogeneous and the field medium (whose grid
//! gradients are atomic adds too).

use scatternerf::fit::{BudgetPolicy, Control, Medium, Session};
use scatternerf::gpu::ContextOptions;
use scatternerf::model::MediumKind;
use scatternerf::testing;

#[test]
fn the_deterministic_mode_gives_the_same_bits_for_the_same_seed() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    if !ctx.caps().int64_atomics {
        eprintln!("skipped: no 64-bit integer atomics on this device");
        return;
    }
    let clip = scatternerf_tests::street(6, 1.5, 4);
    let config = scatternerf::fit::FitConfig { deterministic: true, ..scatternerf_tests::short_fit(40, 3, 16, 16) };
    let run = |medium: MediumKind| {
        let mut s =
            Session::from_scene(&ctx, clip.clone(), &config, Medium::Fixed(medium), BudgetPolicy::Exact).unwrap();
        s.fit(Some(40), 0.0, &mut |_| Control::Continue).unwrap();
        let mut depth = Vec::new();
        s.render(scatternerf::fit::Target::Frame(2), 1.0, &mut |p| depth.push(p.z_depth.to_bits())).unwrap();
        (s.gpu().params().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<u32>>(), depth)
    };
    for medium in [MediumKind::Homogeneous, MediumKind::Field] {
        let (a, b) = (run(medium), run(medium));
        let differ = a.0.iter().zip(&b.0).filter(|(x, y)| x != y).count();
        assert_eq!(differ, 0, "{medium:?}: {differ} of {} parameters differ between two runs", a.0.len());
        assert_eq!(a.1, b.1, "{medium:?}: the rendered depth differs");
    }
    testing::assert_no_validation_messages(&ctx);
}
