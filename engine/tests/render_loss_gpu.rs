//! `render_loss` against the f64 reference on random rays and on hard cases: rays with no
//! samples (sky only), zero-length segments, huge densities (T -> 0 within one segment),
//! infinite tails with and without medium, rays without a depth target, and both airlight
//! weightings. Every output, loss term and gradient is compared.
//!
//! Tolerance: f32 evaluation of a few dozen exp/log/multiply-adds per ray (relative error
//! ~1e-6 each, up to 16 samples summed): 1e-4 relative plus 1e-4 of the quantity's largest
//! magnitude over the batch; a sign or index error is off by O(1).

use scatternerf::gpu::{Arena, BoundKernel, BufferKind, ContextOptions, MemoryPlan, Program};
use scatternerf::kernels::render_loss::{self as rl, Push, RAY_GRAD, RAY_IN, RAY_OUT, SAMPLE_GRAD, SAMPLE_IN};
use scatternerf::kernels::PushConstants;
use scatternerf::reference::render::{
    loss_and_grad, render, AirlightWeighting, LossConfig, RaySamples, RayTarget, Tail,
};
use scatternerf::testing::{self, assert_close, max_abs, Lcg};

const MAX_SAMPLES: usize = 16;

struct Case {
    ray: RaySamples,
    tail: Tail,
    target: RayTarget,
}

fn u(rng: &mut Lcg) -> f64 {
    0.5 * (rng.next_signed() + 1.0)
}

fn cases(rng: &mut Lcg) -> Vec<Case> {
    let prior = [0.8, 0.82, 0.85];
    let mut out = Vec::new();
    for k in 0..70 {
        let n = if k < 3 { 0 } else { 1 + (u(rng) * MAX_SAMPLES as f64) as usize % MAX_SAMPLES };
        let mut ray = RaySamples::default();
        let mut t = 0.5 + u(rng);
        let scale = [0.01, 0.3, 2.0, 20.0][k % 4];
        for i in 0..n {
            let d = match (k % 7, i % 5) {
                (0, 2) => 0.0,
                _ => 0.05 + u(rng),
            };
            ray.t.push(t);
            ray.delta.push(d);
            t += d;
            let sc = if k % 11 == 5 && i == n / 2 {
                1e6
            } else if u(rng) < 0.3 {
                0.0
            } else {
                scale * u(rng)
            };
            ray.sigma_c.push(sc);
            ray.c_c.push([u(rng), u(rng), u(rng)]);
            ray.sigma_p.push(if k % 9 == 4 { 0.0 } else { 0.1 * u(rng) });
            ray.c_p.push([u(rng), u(rng), u(rng)]);
        }
        let length = if k % 3 == 0 { f64::INFINITY } else { 5.0 * u(rng) };
        let tail_sigma = if k % 5 == 1 { 0.0 } else { 0.05 * u(rng) };
        let tail = Tail { sigma_p: tail_sigma, length, c_p: [u(rng), u(rng), u(rng)], c_bg: [u(rng), u(rng), u(rng)] };
        let depth = if k % 4 == 3 { None } else { Some(1.0 + 5.0 * u(rng)) };
        out.push(Case {
            ray,
            tail,
            target: RayTarget { pixel: [u(rng), u(rng), u(rng)], depth, airlight_prior: prior },
        });
    }
    out
}

fn run(weighting: AirlightWeighting) {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let cfg = LossConfig {
        rgb: 1.0,
        airlight: 0.3,
        clear_entropy: 0.05,
        fog_entropy: 0.02,
        depth: 0.01,
        free_space: 0.03,
        airlight_weighting: weighting,
        ..Default::default()
    };
    let cases = cases(&mut Lcg(21));
    let rays = cases.len();
    let mut plan = MemoryPlan::new();
    let f = 4u64;
    let samples = plan.add("samples", (rays * MAX_SAMPLES * SAMPLE_IN) as u64 * f, BufferKind::Storage).unwrap();
    let ray_in = plan.add("rays", (rays * RAY_IN) as u64 * f, BufferKind::Storage).unwrap();
    let sgrads = plan.add("sample_grads", (rays * MAX_SAMPLES * SAMPLE_GRAD) as u64 * f, BufferKind::Storage).unwrap();
    let ray_out = plan.add("ray_out", (rays * RAY_OUT) as u64 * f, BufferKind::Storage).unwrap();
    let rgrads = plan.add("ray_grads", (rays * RAY_GRAD) as u64 * f, BufferKind::Storage).unwrap();
    let constants = plan.add("scene_constants", 64, BufferKind::Storage).unwrap();
    let staging = plan.add("staging", 1 << 20, BufferKind::Staging).unwrap();
    let mut arena = Arena::new(&ctx, plan, 64 << 20).unwrap();

    let mut s = vec![0.0f32; rays * MAX_SAMPLES * SAMPLE_IN];
    let mut r = vec![0.0f32; rays * RAY_IN];
    for (k, c) in cases.iter().enumerate() {
        for i in 0..c.ray.t.len() {
            let b = (k * MAX_SAMPLES + i) * SAMPLE_IN;
            let v = [
                c.ray.t[i],
                c.ray.delta[i],
                c.ray.sigma_c[i],
                c.ray.c_c[i][0],
                c.ray.c_c[i][1],
                c.ray.c_c[i][2],
                c.ray.sigma_p[i],
                c.ray.c_p[i][0],
                c.ray.c_p[i][1],
                c.ray.c_p[i][2],
            ];
            for (j, x) in v.iter().enumerate() {
                s[b + j] = *x as f32;
            }
        }
        let b = k * RAY_IN;
        let v = [
            c.ray.t.len() as f64,
            c.target.pixel[0],
            c.target.pixel[1],
            c.target.pixel[2],
            c.target.depth.unwrap_or(-1.0),
            c.tail.sigma_p,
            c.tail.length,
            c.tail.c_p[0],
            c.tail.c_p[1],
            c.tail.c_p[2],
            c.tail.c_bg[0],
            c.tail.c_bg[1],
            c.tail.c_bg[2],
        ];
        for (j, x) in v.iter().enumerate() {
            r[b + j] = *x as f32;
        }
    }
    // Round the inputs to f32 before the reference sees them, so both start from the same values.
    let cases: Vec<Case> = cases
        .into_iter()
        .map(|mut c| {
            let q = |v: &mut f64| *v = f64::from(*v as f32);
            c.ray
                .t
                .iter_mut()
                .chain(c.ray.delta.iter_mut())
                .chain(c.ray.sigma_c.iter_mut())
                .chain(c.ray.sigma_p.iter_mut())
                .for_each(q);
            c.ray.c_c.iter_mut().chain(c.ray.c_p.iter_mut()).flatten().for_each(q);
            c.target.pixel.iter_mut().chain(c.tail.c_p.iter_mut()).chain(c.tail.c_bg.iter_mut()).for_each(q);
            c.tail.sigma_p = f64::from(c.tail.sigma_p as f32);
            c.tail.length = f64::from(c.tail.length as f32);
            c.target.depth = c.target.depth.map(|d| f64::from(d as f32));
            c
        })
        .collect();
    let slice = |id| arena.slice(id);
    let (s_samples, s_rays, s_sg, s_out, s_rg, s_constants) =
        (slice(samples), slice(ray_in), slice(sgrads), slice(ray_out), slice(rgrads), slice(constants));
    arena.upload_f32(staging, s_samples, &s).unwrap();
    arena.upload_f32(staging, s_rays, &r).unwrap();
    // The prior travels in the scene constants (floats 6..8), after the sampler's normalisation.
    let prior = cases[0].target.airlight_prior;
    let p32 = prior.map(|v| v as f32);
    arena
        .upload(staging, s_constants, &scatternerf::kernels::sample_rays::scene_constants(1.0, 2.0, 3.0, [0.0; 3], p32))
        .unwrap();
    let kernel = BoundKernel::new(
        &ctx,
        ctx.pipeline(&rl::DECL, &rl::spec(MAX_SAMPLES as u32)).unwrap(),
        &rl::Bindings {
            samples: s_samples,
            rays: s_rays,
            sample_grads: s_sg,
            ray_out: s_out,
            ray_grads: s_rg,
            scene_constants: s_constants,
        }
        .slices(),
        "render_loss",
    )
    .unwrap();
    let grad_scale = 0.5f32;
    let push = Push::new(rays as u32, grad_scale, &cfg);
    let mut prog = Program::record(&ctx, 1, false, |rec| {
        rec.dispatch(&kernel, push.bytes(), [scatternerf::kernels::groups_for(rays as u32, rl::WG), 1, 1])
    })
    .unwrap();
    prog.run().unwrap();
    let out = arena.download_f32(staging, s_out, rays * RAY_OUT).unwrap();
    let sg = arena.download_f32(staging, s_sg, rays * MAX_SAMPLES * SAMPLE_GRAD).unwrap();
    let rg = arena.download_f32(staging, s_rg, rays * RAY_GRAD).unwrap();

    // Gather the reference in the kernel's layouts.
    let mut ref_out = vec![0.0f64; rays * RAY_OUT];
    let (mut ref_sg, mut gpu_sg) = (Vec::new(), Vec::new());
    let mut ref_rg = vec![0.0f64; rays * RAY_GRAD];
    let gs = f64::from(grad_scale);
    for (k, c) in cases.iter().enumerate() {
        let rr = render(&c.ray, &c.tail, 1.0);
        let (l, g) = loss_and_grad(&c.ray, &c.tail, &c.target, &cfg);
        let o = [
            rr.foggy[0],
            rr.foggy[1],
            rr.foggy[2],
            rr.clear[0],
            rr.clear[1],
            rr.clear[2],
            rr.depth,
            rr.transmission,
            rr.opacity,
            l.rgb,
            l.airlight,
            l.clear_entropy,
            l.fog_entropy,
            l.depth,
            l.total,
            l.free_space,
        ];
        ref_out[k * RAY_OUT..(k + 1) * RAY_OUT].copy_from_slice(&o);
        for i in 0..c.ray.t.len() {
            let v = [
                g.sigma_c[i],
                g.c_c[i][0],
                g.c_c[i][1],
                g.c_c[i][2],
                g.sigma_p[i],
                g.c_p[i][0],
                g.c_p[i][1],
                g.c_p[i][2],
            ];
            ref_sg.extend(v.iter().map(|x| x * gs));
            let b = (k * MAX_SAMPLES + i) * SAMPLE_GRAD;
            gpu_sg.extend_from_slice(&sg[b..b + SAMPLE_GRAD]);
        }
        let v = [g.tail_sigma_p, g.tail_c_p[0], g.tail_c_p[1], g.tail_c_p[2], g.c_bg[0], g.c_bg[1], g.c_bg[2], 0.0];
        for (j, x) in v.iter().enumerate() {
            ref_rg[k * RAY_GRAD + j] = x * gs;
        }
    }
    let names = [
        "foggy.r",
        "foggy.g",
        "foggy.b",
        "clear.r",
        "clear.g",
        "clear.b",
        "depth",
        "transmission",
        "opacity",
        "loss rgb",
        "loss airlight",
        "loss clear entropy",
        "loss fog entropy",
        "loss depth",
        "loss total",
        "loss free space",
    ];
    for (j, name) in names.iter().enumerate() {
        let g: Vec<f32> = (0..rays).map(|k| out[k * RAY_OUT + j]).collect();
        let r: Vec<f64> = (0..rays).map(|k| ref_out[k * RAY_OUT + j]).collect();
        assert_close(&format!("{weighting:?} {name}"), &g, &r, 1e-4, 1e-4 * max_abs(&r) + 1e-7);
    }
    for j in 0..SAMPLE_GRAD {
        let g: Vec<f32> = gpu_sg.iter().skip(j).step_by(SAMPLE_GRAD).copied().collect();
        let r: Vec<f64> = ref_sg.iter().skip(j).step_by(SAMPLE_GRAD).copied().collect();
        let name = ["d sigma_c", "d c_c.r", "d c_c.g", "d c_c.b", "d sigma_p", "d c_p.r", "d c_p.g", "d c_p.b"][j];
        assert_close(&format!("{weighting:?} {name}"), &g, &r, 1e-4, 1e-4 * max_abs(&r) + 1e-9);
    }
    assert_close(&format!("{weighting:?} ray gradients"), &rg, &ref_rg, 1e-4, 1e-4 * max_abs(&ref_rg) + 1e-9);
    drop(prog);
    drop(kernel);
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn render_loss_matches_the_reference_with_the_physical_airlight_weighting() {
    run(AirlightWeighting::Physical);
}

#[test]
fn render_loss_matches_the_reference_with_the_printed_airlight_weighting() {
    run(AirlightWeighting::Printed);
}
