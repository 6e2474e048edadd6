//! The hash encoding and its backward scatter against the f64 reference, with dense and
//! hashed levels, points on the unit cube's faces and corners, both atomic variants, the
//! subgroup-merged scatter (on some levels and on all) and the
//! deterministic mode's fixed point (with fixed_to_float: the same bits run after run, and a
//! non-finite contribution turns every gradient into NaN).
//!
//! Tolerance: in f32 the cell fraction f = u N - floor(u N) carries an absolute error of about
//! N u 2^-24 (6e-6 at N = 96), which moves every trilinear weight by as much: the forward
//! allows 8 N 2^-24 times the largest table value. The backward adds up to a few hundred
//! contributions per table entry in arbitrary order, each with that weight error: 1e-4 of the
//! largest gradient. Wrong corners or indices give O(1) errors.

use scatternerf::gpu::{BoundKernel, ContextOptions, Program};
use scatternerf::kernels::{
    self, fixed_to_float as ftf, hash_encode as he, hash_encode_backward as heb, PushConstants,
};
use scatternerf::model::field_layout::{FieldConfig, HashGridConfig};
use scatternerf::reference::field;
use scatternerf::testing::{self, assert_close, max_abs, Lcg, Scratch};

/// Which scatter runs: the device's choice, or one variant with the resolution up to which the
/// merged one merges.
#[derive(Clone, Copy)]
enum Scatter {
    Chosen,
    Variant(&'static scatternerf::gpu::KernelDecl, u32),
}

fn run(opts: ContextOptions, deterministic: bool, scatter: Scatter) {
    // Every feature count the layout allows; one level fewer with 1 feature, so that the kernel's
    // pairs of floats end on a half pair (the float after the levels is zeroed).
    for (features, levels) in [(2, 6), (1, 5), (4, 3)] {
        run_grid(opts.clone(), deterministic, scatter, features, levels);
    }
}

fn run_grid(opts: ContextOptions, deterministic: bool, scatter: Scatter, features: u32, levels: u32) {
    let Some(ctx) = testing::context(opts) else { return };
    if matches!(scatter, Scatter::Variant(d, _) if d.name == heb::DECL_MERGED.name)
        && !(ctx.caps().subgroup_ops && ctx.caps().float32_atomic_add)
    {
        eprintln!("skipped: no subgroup operations or float atomics on this device");
        return;
    }
    if deterministic && !ctx.caps().int64_atomics {
        eprintln!("skipped: no 64-bit integer atomics on this device");
        return;
    }
    let cfg = FieldConfig {
        grid: HashGridConfig { levels, features, log2_table: 12, base_resolution: 4, max_resolution: 96 },
        ..Default::default()
    };
    let layout = cfg.layout().unwrap();
    assert!(layout.levels.iter().any(|l| l.hashed) && layout.levels.iter().any(|l| !l.hashed));
    let grid_floats = layout.density_offset as usize;
    let mut rng = Lcg(77);
    let params: Vec<f32> = (0..grid_floats).map(|_| rng.next_signed() as f32).collect();
    let mut pos: Vec<[f64; 3]> = (0..300).map(|_| [0.0; 3].map(|_: f64| 0.5 * (rng.next_signed() + 1.0))).collect();
    pos.extend([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.5], [0.25, 0.5, 0.75]]);
    // Rays' consecutive samples, as a training step orders them: many adds to one entry from
    // neighbouring invocations. 37 samples a ray, so that rays straddle workgroups.
    for _ in 0..12 {
        let o = [0.0; 3].map(|_: f64| 0.5 * (rng.next_signed() + 1.0));
        let d = [0.0; 3].map(|_: f64| 0.02 * rng.next_signed());
        pos.extend((0..37).map(|s| [0, 1, 2].map(|k| (o[k] + f64::from(s) * d[k]).clamp(0.0, 1.0))));
    }
    let pos32: Vec<f32> = pos.iter().flatten().map(|&v| v as f32).collect();
    let pos: Vec<[f64; 3]> = pos32.chunks(3).map(|c| [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])]).collect();
    let n = pos.len();
    let stride = 16usize;
    let dims = layout.config.grid.output_dims() as usize;
    let mut sc = Scratch::new(
        &ctx,
        &[
            ("pos", (n * 12) as u64),
            ("levels", 256),
            ("params", (grid_floats * 4) as u64),
            ("enc", (n * stride * 4) as u64),
            ("grads", (grid_floats * 4) as u64),
            ("acc", (grid_floats as u64 + 1) * ftf::ELEMENT_BYTES),
        ],
    )
    .unwrap();
    sc.put_f32("pos", &pos32).unwrap();
    sc.put_u32("levels", &he::level_table(&layout.levels, 0)).unwrap();
    sc.put_f32("params", &params).unwrap();
    sc.put_f32("grads", &vec![0.0; grid_floats]).unwrap();
    // Every 5th point's gradient row is zero (a terminated sample's): it adds nothing.
    let d_enc: Vec<f32> = (0..n * stride)
        .map(|k| if k % stride < dims && (k / stride) % 5 != 3 { rng.next_signed() as f32 } else { 0.0 })
        .collect();

    let fwd = BoundKernel::new(
        &ctx,
        ctx.pipeline(&he::DECL, &he::spec(&layout)).unwrap(),
        &he::Bindings {
            pos: sc.slice("pos"),
            levels: sc.slice("levels"),
            params: sc.slice("params"),
            enc: sc.slice("enc"),
        }
        .slices(),
        "hash_encode",
    )
    .unwrap();
    let groups = [kernels::groups_for(n as u32, he::WG), 1, 1];
    let mut p = Program::record(&ctx, 1, false, |r| {
        r.dispatch(&fwd, he::Push { points: n as u32, out_stride: stride as u32 }.bytes(), groups)
    })
    .unwrap();
    sc.put_f32("enc", &vec![7.0; n * stride]).unwrap();
    p.run().unwrap();
    let enc = sc.get_f32("enc", n * stride).unwrap();
    if dims % 2 == 1 {
        assert!((0..n).all(|k| enc[k * stride + dims] == 0.0), "the float after an odd encoding is not zeroed");
    }
    let p64: Vec<f64> = params.iter().map(|&v| f64::from(v)).collect();
    let mut gpu_enc = Vec::new();
    let mut ref_enc = Vec::new();
    for (k, u) in pos.iter().enumerate() {
        ref_enc.extend(field::hash_encode(&layout, &p64, *u));
        gpu_enc.extend_from_slice(&enc[k * stride..k * stride + dims]);
    }
    let max_res = f64::from(layout.levels.last().unwrap().resolution);
    let weight_err = 8.0 * max_res * f64::from(f32::EPSILON) / 2.0;
    assert_close(&format!("hash encoding ({features} features)"), &gpu_enc, &ref_enc, 1e-5, weight_err * max_abs(&p64));

    sc.put_f32("enc", &d_enc).unwrap();
    let (decl, merge_resolution) = match scatter {
        Scatter::Chosen => (heb::decl(ctx.caps(), deterministic), 0),
        Scatter::Variant(d, r) => (d, r),
    };
    sc.put_u32("acc", &vec![0; 2 * grid_floats + 2]).unwrap();
    let bwd = BoundKernel::new(
        &ctx,
        ctx.pipeline(decl, &heb::spec(decl, &layout, merge_resolution)).unwrap(),
        &heb::Bindings {
            pos: sc.slice("pos"),
            levels: sc.slice("levels"),
            d_enc: sc.slice("enc"),
            grads: sc.slice(if deterministic { "acc" } else { "grads" }),
        }
        .slices(),
        "hash_encode_backward",
    )
    .unwrap();
    let convert = BoundKernel::new(
        &ctx,
        ctx.pipeline(&ftf::DECL, &[ftf::WG as i32]).unwrap(),
        &ftf::Bindings { acc: sc.slice("acc"), grads: sc.slice("grads") }.slices(),
        "fixed_to_float",
    )
    .unwrap();
    let mut p = Program::record(&ctx, 2, false, |r| {
        r.dispatch(&bwd, heb::Push { points: n as u32, in_stride: stride as u32 }.bytes(), groups)?;
        if deterministic {
            let count = grid_floats as u32;
            r.dispatch(&convert, ftf::Push { count }.bytes(), [kernels::groups_for(count, ftf::WG), 1, 1])?;
        }
        Ok(())
    })
    .unwrap();
    p.run().unwrap();
    let g = sc.get_f32("grads", grid_floats).unwrap();
    let mut want = vec![0.0; grid_floats];
    for (k, u) in pos.iter().enumerate() {
        let d: Vec<f64> = d_enc[k * stride..k * stride + dims].iter().map(|&v| f64::from(v)).collect();
        field::hash_encode_backward(&layout, *u, &d, &mut want);
    }
    assert_close(&format!("grid gradients ({})", decl.name), &g, &want, 1e-5, 1e-4 * max_abs(&want));
    if deterministic {
        // The accumulator was zeroed by the conversion: a second run gives the same bits.
        sc.put_f32("grads", &vec![0.0; grid_floats]).unwrap();
        p.run().unwrap();
        let again = sc.get_f32("grads", grid_floats).unwrap();
        let differ = g.iter().zip(&again).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
        assert_eq!(differ, 0, "{differ} of {grid_floats} gradients differ between two runs");
        // One non-finite contribution poisons every gradient (the optimiser then skips the step).
        let mut bad = d_enc.clone();
        bad[stride * 7] = f32::NAN;
        sc.put_f32("enc", &bad).unwrap();
        sc.put_f32("grads", &vec![0.0; grid_floats]).unwrap();
        p.run().unwrap();
        let poisoned = sc.get_f32("grads", grid_floats).unwrap();
        assert!(poisoned.iter().all(|v| v.is_nan()), "a NaN contribution did not reach every gradient");
    }
    drop(p);
    drop((fwd, bwd, convert));
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn hash_encoding_matches_the_reference_with_the_devices_scatter() {
    run(ContextOptions::default(), false, Scatter::Chosen);
}

#[test]
fn hash_encoding_matches_the_reference_merged_on_some_levels_or_all() {
    // The test grids' levels run from resolution 4 to 96: 12 merges the coarsest two or three,
    // 1 << 16 every level (the hashed ones too, where cells of a subgroup collide in the table).
    for r in [12, 1 << 16] {
        run(ContextOptions::default(), false, Scatter::Variant(&heb::DECL_MERGED, r));
    }
}

#[test]
fn hash_encoding_matches_the_reference_in_fixed_point_bit_for_bit() {
    run(ContextOptions::default(), true, Scatter::Chosen);
}

#[test]
fn hash_encoding_matches_the_reference_with_the_compare_and_swap_fallback() {
    run(ContextOptions { disable_float_atomics: true, ..Default::default() }, false, Scatter::Chosen);
}
