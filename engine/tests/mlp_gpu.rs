//! Both MLP paths and all three weight-gradient reductions against the f64 reference, on
//! several shapes and on batch sizes that are not multiples of the workgroup size.
//!
//! Tolerances: the GPU accumulates in f32 (unit roundoff u = 6e-8). A dot product of n terms
//! has error <= n u sum|a_i b_i|; over a 4-layer, 128-wide network and a weight gradient
//! summed over 1000 rows, the worst case is ~1e3 * 6e-8 = 6e-5 of the largest magnitude
//! involved. We allow 3e-4 of the quantity's largest |value| plus 1e-4 relative: 5x the
//! worst-case bound, while a wrong index, a missing row or a wrong activation derivative
//! produces errors of order 1 (they do: flipping any kernel's layout breaks these tests).
//! ReLU kinks are kept away: rows where any hidden pre-activation is within 1e-3 of zero get
//! a zero output gradient, so f32/f64 disagreement about which side of the kink they are on
//! cannot matter.

use scatternerf::gpu::{ContextOptions, Program};
use scatternerf::kernels::mlp_weight_grad::GradReduce;
use scatternerf::model::{Activation, MlpShape};
use scatternerf::network::{AdamConfig, MlpPath};
use scatternerf::reference;
use scatternerf::testing::{self, assert_close, max_abs, Lcg, MlpFixture};

const KINK: f64 = 1e-3;

struct Case {
    shape: MlpShape,
    rows: u32,
    /// Rows whose output gradient is zero in runs, as a ray's samples behind its clear
    /// termination are (every row r with r % 48 >= 17).
    zero_runs: bool,
}

fn run_case(ctx: &std::sync::Arc<scatternerf::gpu::Context>, case: &Case, reduce: GradReduce, seed: u64) {
    let shape = case.shape;
    let rows = case.rows;
    let mut rng = Lcg(seed);
    let mut fx = MlpFixture::new(ctx, shape, rows, reduce, AdamConfig::default()).unwrap();
    let layout = fx.mlp.layout().clone();
    let params = fx.randomize_params(&mut rng).unwrap();
    let (n_in, n_out) = (shape.in_padded() as usize, shape.out_padded() as usize);
    let x: Vec<f32> = (0..rows as usize * n_in)
        .map(|k| if k % n_in < shape.n_in as usize { rng.next_signed() as f32 } else { 0.0 })
        .collect();
    let p64: Vec<f64> = params.iter().map(|&v| f64::from(v)).collect();
    let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
    let (acts, pres) = reference::mlp::forward_with_pre_activations(&layout, &p64, &x64, rows as usize);
    let near_kink = |r: usize| {
        pres[..pres.len() - 1].iter().zip(&layout.layers).any(|(z, l)| {
            let w = l.n_out as usize;
            z[r * w..(r + 1) * w].iter().any(|v| v.abs() < KINK)
        })
    };
    let mut dy = vec![0.0f32; rows as usize * n_out];
    for r in 0..rows as usize {
        let behind_termination = case.zero_runs && r % 48 >= 17;
        if !(near_kink(r) || behind_termination) {
            for j in 0..shape.n_out as usize {
                dy[r * n_out + j] = rng.next_signed() as f32;
            }
        }
    }
    let dy64: Vec<f64> = dy.iter().map(|&v| f64::from(v)).collect();
    let (dparams, dx) = reference::mlp::backward(&layout, &p64, &x64, &acts, &dy64, rows as usize);
    let out_ref = acts.last().unwrap();

    for path in [MlpPath::PerLayer, MlpPath::Fused] {
        let what = format!("{shape:?} rows {rows} {path:?} {reduce:?}");
        fx.clear_optimizer().unwrap();
        fx.upload_input(&x).unwrap();
        fx.upload_output_grad(&dy).unwrap();
        let mut prog = Program::record(ctx, 64, false, |r| {
            fx.mlp.record_forward_on(r, rows, path)?;
            fx.mlp.record_backward_on(r, rows, true, path)
        })
        .unwrap();
        // The backward pass overwrites dy with dz, so upload it right before the run.
        prog.run().unwrap();
        let out = fx.download_output(rows).unwrap();
        assert_close(&format!("{what}: output"), &out, out_ref, 1e-4, 3e-4 * max_abs(out_ref));
        let g = fx.download_params_like(fx.grads).unwrap();
        assert_close(&format!("{what}: weight gradients"), &g, &dparams, 1e-4, 3e-4 * max_abs(&dparams));
        let d = fx.download_d_input(rows).unwrap();
        assert_close(&format!("{what}: input gradient"), &d, &dx, 1e-4, 3e-4 * max_abs(&dx));
        for (k, v) in g.iter().enumerate() {
            if layout.is_padding(k as u32) {
                assert_eq!(*v, 0.0, "{what}: padding parameter {k} got gradient {v}");
            }
        }
    }
}

fn cases() -> Vec<Case> {
    let s = |n_in, width, hidden, n_out, output| MlpShape { n_in, width, hidden, n_out, output };
    vec![
        Case { shape: s(3, 16, 1, 1, Activation::Sigmoid), rows: 1, zero_runs: false },
        Case { shape: s(32, 64, 2, 16, Activation::None), rows: 1000, zero_runs: false },
        Case { shape: s(16, 128, 3, 4, Activation::Softplus), rows: 77, zero_runs: false },
        Case { shape: s(7, 32, 4, 3, Activation::Exp), rows: 300, zero_runs: false },
        Case { shape: s(128, 16, 1, 128, Activation::Relu), rows: 65, zero_runs: false },
        Case { shape: s(32, 32, 2, 16, Activation::Sigmoid), rows: 960, zero_runs: true },
    ]
}

#[test]
fn both_paths_match_the_reference_with_deterministic_reduction() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    for (i, case) in cases().iter().enumerate() {
        run_case(&ctx, case, GradReduce::Partials, 11 + i as u64);
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn atomic_reductions_match_the_reference() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let case = &cases()[1];
    run_case(&ctx, case, GradReduce::AtomicCas, 5);
    if ctx.caps().float32_atomic_add {
        run_case(&ctx, case, GradReduce::AtomicFloat, 5);
    } else {
        eprintln!("SKIPPED float-atomic path: the device lacks shaderBufferFloat32AtomicAdd");
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn forced_fallback_refuses_float_atomics_and_runs_compare_and_swap() {
    let Some(ctx) = testing::context(ContextOptions { disable_float_atomics: true, ..Default::default() }) else {
        return;
    };
    assert!(!ctx.caps().float32_atomic_add);
    let shape = cases()[1].shape;
    match MlpFixture::new(&ctx, shape, 64, GradReduce::AtomicFloat, AdamConfig::default()) {
        Err(scatternerf::Error::Unsupported(m)) => assert!(m.contains("float atomics"), "{m}"),
        Err(e) => panic!("expected Unsupported, got {e}"),
        Ok(_) => panic!("float atomics must be refused when disabled"),
    }
    run_case(&ctx, &cases()[3], GradReduce::AtomicCas, 9);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn path_choice_measures_both_and_can_be_forced() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let shape = MlpShape { n_in: 32, width: 64, hidden: 2, n_out: 16, output: Activation::None };
    let mut fx = MlpFixture::new(&ctx, shape, 2048, GradReduce::Partials, AdamConfig::default()).unwrap();
    fx.randomize_params(&mut Lcg(1)).unwrap();
    let x = vec![0.25f32; 2048 * 32];
    fx.upload_input(&x).unwrap();
    let m = fx.mlp.choose_path(&ctx, scatternerf::network::PathChoice::Auto, 2048, 3).unwrap();
    let (a, b) = (m.per_layer_ms.unwrap(), m.fused_ms.unwrap());
    assert!(a > 0.0 && b > 0.0, "{m:?}");
    assert_eq!(m.chosen, if b < a { MlpPath::Fused } else { MlpPath::PerLayer });
    assert_eq!(fx.mlp.path(), m.chosen);
    let forced = fx.mlp.choose_path(&ctx, scatternerf::network::PathChoice::Force(MlpPath::Fused), 2048, 3).unwrap();
    assert_eq!((forced.chosen, fx.mlp.path()), (MlpPath::Fused, MlpPath::Fused));
    testing::assert_no_validation_messages(&ctx);
}
