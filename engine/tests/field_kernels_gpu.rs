//! The field glue kernels against the reference: `sample_rays` (camera model with distortion,
//! uniform and cleared (occupancy-grid) sample placement,
//! pixel choice, segments, contraction), `field_head` / `field_head_backward` (density and
//! colour heads, medium and background parameters with their summed gradients) and the colour
//! input builder with its backward.

use scatternerf::data::camera::{ray, Distortion, Intrinsics, Pose};
use scatternerf::data::color::srgb_to_linear;
use scatternerf::gpu::{BoundKernel, ContextOptions, Program};
use scatternerf::kernels::{
    self, field_color_input as cin, field_color_input_backward as cinb, field_head as head,
    field_head_backward as headb, fixed_to_float as ftf, sample_rays as sr, PushConstants,
};
use scatternerf::model::MediumKind;
use scatternerf::reference::field::{
    contract, density, medium_airlight, medium_grid_corner, medium_log_sigma, sigmoid, spherical_harmonics,
};
use scatternerf::reference::sampling;
use scatternerf::testing::{self, assert_close, max_abs, Lcg, Scratch};

fn cameras() -> Vec<(Intrinsics, Pose)> {
    let a = Intrinsics { width: 24, height: 16, fx: 20.0, fy: 21.0, cx: 12.5, cy: 7.5, distortion: None };
    let b = Intrinsics {
        width: 20,
        height: 12,
        fx: 15.0,
        fy: 15.0,
        cx: 10.0,
        cy: 6.0,
        distortion: Some(Distortion { k1: 0.05, k2: -0.02, p1: 0.001, p2: -0.002 }),
    };
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    let p0: Pose = [[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, 1.5], [0.0, 0.0, 1.0, -2.0], [0.0, 0.0, 0.0, 1.0]];
    let p1: Pose = [[c, 0.0, s, -1.0], [0.0, 1.0, 0.0, 1.4], [-s, 0.0, c, -5.0], [0.0, 0.0, 0.0, 1.0]];
    vec![(a, p0), (b, p1)]
}

#[test]
fn sample_rays_matches_the_camera_model_and_the_contraction() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let cams = cameras();
    let samples = 8u32;
    let rays = 256u32;
    let pixels: u32 = cams.iter().map(|(i, _)| i.width * i.height).sum();
    let mut words = Vec::new();
    let mut first = 0;
    for (i, p) in &cams {
        words.extend_from_slice(&sr::camera_words(i, p, first));
        first += i.width * i.height;
    }
    let mut rng = Lcg(5);
    let rgba: Vec<u32> = (0..pixels).map(|_| (rng.next_signed().abs() * 16_777_215.0) as u32 | 0xff00_0000).collect();
    let depth: Vec<f32> = (0..pixels).map(|k| if k % 3 == 0 { 0.0 } else { 2.0 + k as f32 * 0.01 }).collect();
    let n = (rays * samples) as u64;
    let mut sc = Scratch::new(
        &ctx,
        &[
            ("cameras", words.len() as u64 * 4),
            ("pixels", u64::from(pixels) * 4),
            ("depth", u64::from(pixels) * 4),
            ("train", 8),
            ("state", 64),
            ("samples", n * 40),
            ("rays", u64::from(rays) * 64),
            ("pos", n * 12),
            ("dirs", u64::from(rays) * 16),
            ("render_params", 16),
            ("occupancy", 8 * 8 * 8 * 4),
            ("scene_constants", sr::SCENE_CONSTANTS_BYTES),
        ],
    )
    .unwrap();
    sc.put_f32("cameras", &words).unwrap();
    sc.put_u32("pixels", &rgba).unwrap();
    sc.put_f32("depth", &depth).unwrap();
    sc.put_u32("train", &[1, 1]).unwrap();
    sc.put_u32("state", &[7, 0, 0, 0]).unwrap();
    let b = sr::Bindings {
        cameras: sc.slice("cameras"),
        pixels: sc.slice("pixels"),
        depth: sc.slice("depth"),
        train_frames: sc.slice("train"),
        optim_state: sc.slice("state"),
        samples: sc.slice("samples"),
        rays: sc.slice("rays"),
        positions: sc.slice("pos"),
        dirs: sc.slice("dirs"),
        render_params: sc.slice("render_params"),
        occupancy: sc.slice("occupancy"),
        scene_constants: sc.slice("scene_constants"),
    };
    // A random occupancy grid: a third of the cells dense, the rest empty.
    let occ_res = 8u32;
    let grid: Vec<f32> = (0..occ_res.pow(3))
        .map(|_| if rng.next_signed() > 0.33 { 0.0 } else { 5.0 * rng.next_signed().abs() as f32 })
        .collect();
    sc.put_f32("occupancy", &grid).unwrap();
    let empty = [0.0f32];
    let (centre, radius, near, far) = ([0.0, 1.0, -3.0], 4.0, 0.1, 60.0);
    let push = |seed| sr::Push { rays, seed };
    // The normalisation travels in the scene constants (the airlight prior after it is not read).
    let constants = sr::scene_constants(near, far, radius, centre, [0.0; 3]);
    let words: Vec<u32> = constants.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    sc.put_u32("scene_constants", &words).unwrap();
    let range = sampling::Range {
        near: f64::from(near),
        far: f64::from(far),
        radius: f64::from(radius),
        centre: centre.map(f64::from),
    };
    for (res, mode, frame) in [
        (0, sr::MODE_RENDER, 1u32),
        (0, sr::MODE_TRAIN, 0),
        (occ_res, sr::MODE_RENDER, 1),
        (occ_res, sr::MODE_TRAIN, 0),
    ] {
        let occ = if res == 0 {
            sampling::Occupancy { res: 1, sigma: &empty }
        } else {
            sampling::Occupancy { res, sigma: &grid }
        };
        sc.put_u32("render_params", &[frame, 3, 0, 0]).unwrap();
        let k = BoundKernel::new(
            &ctx,
            ctx.pipeline(&sr::DECL, &sr::spec(samples, mode, true, res)).unwrap(),
            &b.slices(),
            "sample_rays",
        )
        .unwrap();
        let mut p = Program::record(&ctx, 1, false, |r| {
            r.dispatch(&k, push(99).bytes(), [kernels::groups_for(rays, sr::WG), 1, 1])
        })
        .unwrap();
        p.run().unwrap();
        let ri = sc.get_f32("rays", rays as usize * 16).unwrap();
        let dirs = sc.get_f32("dirs", rays as usize * 4).unwrap();
        let si = sc.get_f32("samples", n as usize * 10).unwrap();
        let pos = sc.get_f32("pos", n as usize * 3).unwrap();
        let (mut gpu, mut want) = (Vec::new(), Vec::new());
        let mut seen = std::collections::HashSet::new();
        for r in 0..rays as usize {
            let (f, x, y) = (ri[r * 16 + 13] as usize, ri[r * 16 + 14] as u32, ri[r * 16 + 15] as u32);
            let (intr, pose) = &cams[f];
            if mode == sr::MODE_RENDER {
                let p = (3 + r as u32).min(intr.width * intr.height - 1);
                assert_eq!((f, x, y), (1, p % intr.width, p / intr.width), "render mode visits pixels in order");
            } else {
                assert_eq!(f, 1, "only the training frame is drawn");
                seen.insert((x, y));
            }
            let reference = ray(intr, pose, f64::from(x) + 0.5, f64::from(y) + 0.5);
            let first: u32 = cams[..f].iter().map(|(i, _)| i.width * i.height).sum();
            let pi = (first + y * intr.width + x) as usize;
            let rgb = [rgba[pi] & 255, (rgba[pi] >> 8) & 255, (rgba[pi] >> 16) & 255]
                .map(|v| srgb_to_linear(f64::from(v) / 255.0));
            let z = f64::from(depth[pi]);
            let target = if z > 0.0 { z * reference.z_to_distance } else { -1.0 };
            gpu.extend_from_slice(&dirs[r * 4..r * 4 + 3]);
            want.extend_from_slice(&reference.dir);
            gpu.extend_from_slice(&ri[r * 16 + 1..r * 16 + 5]);
            want.extend_from_slice(&[rgb[0], rgb[1], rgb[2], target]);
            let bounds = sampling::boundaries(
                &occ,
                &range,
                reference.origin,
                reference.dir,
                samples as usize,
                (sr::CANDIDATES_PER_SAMPLE * samples) as usize,
            );
            let mut t_end: Option<f64> = None;
            for i in 0..samples as usize {
                let s = r * samples as usize + i;
                let (t, d) = (f64::from(si[s * 10]), f64::from(si[s * 10 + 1]));
                let t_ref = range.t_of(bounds[i]);
                assert!(
                    (t - t_ref).abs() < 1e-3 * t_ref,
                    "grid {res}: ray {r} sample {i} starts at {t}, reference {t_ref}"
                );
                if let Some(e) = t_end {
                    assert!((t - e).abs() < 1e-4 * e, "segments are contiguous");
                } else {
                    assert!((t - f64::from(near)).abs() < 1e-6);
                }
                t_end = Some(t + d);
                if mode == sr::MODE_RENDER {
                    let te = t + 0.5 * d;
                    let p = [0, 1, 2].map(|a| reference.origin[a] + te * reference.dir[a]);
                    let q = contract(p, centre.map(f64::from), f64::from(radius));
                    gpu.extend_from_slice(&pos[s * 3..s * 3 + 3]);
                    want.extend_from_slice(&q);
                }
            }
            assert!((t_end.unwrap() - f64::from(far)).abs() < 1e-3 * f64::from(far), "last segment ends at far");
        }
        assert_close(&format!("sample_rays mode {mode} grid {res}"), &gpu, &want, 1e-4, 2e-5);
        if mode == sr::MODE_TRAIN {
            assert!(seen.len() > 100, "pixels are drawn spread over the frame ({} distinct)", seen.len());
        }
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn field_head_and_colour_input_match_the_reference_forward_and_backward() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let (samples_per_ray, rays) = (4u32, 50u32);
    let n = samples_per_ray * rays;
    let (d_stride, c_stride, in_stride, geo) = (16usize, 4usize, 32usize, 15u32);
    let m = 64u32;
    let mut rng = Lcg(9);
    let d_out: Vec<f32> = (0..n as usize * d_stride)
        .map(|k| if k % d_stride == 0 { (3.0 * rng.next_signed() + 4.0) as f32 } else { rng.next_signed() as f32 })
        .collect();
    let c_out: Vec<f32> = (0..n as usize * c_stride).map(|_| (0.5 + 0.5 * rng.next_signed()) as f32).collect();
    let mut params = vec![0.0f32; 128];
    for v in &mut params[m as usize..m as usize + 7] {
        *v = rng.next_signed() as f32;
    }
    params[m as usize] = -3.0;
    let dirs: Vec<f32> = (0..rays)
        .flat_map(|_| {
            let v = [rng.next_signed(), rng.next_signed(), rng.next_signed()];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [(v[0] / l) as f32, (v[1] / l) as f32, (v[2] / l) as f32, 0.0]
        })
        .collect();
    let sg: Vec<f32> = (0..n as usize * 8).map(|_| rng.next_signed() as f32).collect();
    let rg: Vec<f32> = (0..rays as usize * 8).map(|_| rng.next_signed() as f32).collect();
    let c_din: Vec<f32> = (0..n as usize * in_stride).map(|_| rng.next_signed() as f32).collect();
    let groups = kernels::groups_for(n, headb::WG);
    let pos: Vec<f32> = (0..n * 3).map(|_| (0.5 + 0.5 * rng.next_signed()) as f32).collect();
    let mut sc = Scratch::new(
        &ctx,
        &[
            ("pos", u64::from(n) * 12),
            ("grads", 512),
            ("d_out", (d_out.len() * 4) as u64),
            ("c_out", (c_out.len() * 4) as u64),
            ("params", 512),
            ("samples", u64::from(n) * 40),
            ("rays", u64::from(rays) * 64),
            ("dirs", (dirs.len() * 4) as u64),
            ("c_in", u64::from(n) * in_stride as u64 * 4),
            ("sg", (sg.len() * 4) as u64),
            ("rg", (rg.len() * 4) as u64),
            ("c_grads", (c_out.len() * 4) as u64),
            ("d_grads", (d_out.len() * 4) as u64),
            ("partials", u64::from(groups) * 32),
            ("c_din", (c_din.len() * 4) as u64),
            ("render_params", 16),
        ],
    )
    .unwrap();
    let zeros = vec![0.0f32; 128];
    for (name, data) in [
        ("pos", &pos),
        ("grads", &zeros),
        ("d_out", &d_out),
        ("c_out", &c_out),
        ("params", &params),
        ("dirs", &dirs),
        ("sg", &sg),
        ("rg", &rg),
        ("c_din", &c_din),
        // frame 0, first ray 0 (zero bits), fog scale 0.5: the render program's path.
        ("render_params", &vec![0.0, 0.0, 0.5, 0.0]),
    ] {
        sc.put_f32(name, data).unwrap();
    }
    let s = |name| sc.slice(name);
    let bind = |decl, spec: &[i32], slices: &[scatternerf::gpu::BufferSlice]| {
        BoundKernel::new(&ctx, ctx.pipeline(decl, spec).unwrap(), slices, "k").unwrap()
    };
    let k_head = bind(
        &head::DECL,
        &head::spec(samples_per_ray, MediumKind::Homogeneous),
        &head::Bindings {
            d_out: s("d_out"),
            c_out: s("c_out"),
            params: s("params"),
            samples: s("samples"),
            rays: s("rays"),
            pos: s("pos"),
            render_params: s("render_params"),
        }
        .slices(),
    );
    let k_headb = bind(
        headb::decl(ctx.caps().float32_atomic_add, false),
        &headb::spec(samples_per_ray, MediumKind::Homogeneous),
        &headb::Bindings {
            d_out: s("d_out"),
            sample_grads: s("sg"),
            ray_grads: s("rg"),
            params: s("params"),
            c_grads: s("c_grads"),
            d_grads: s("d_grads"),
            partials: s("partials"),
            pos: s("pos"),
            grads: s("grads"),
        }
        .slices(),
    );
    let k_cin = bind(
        &cin::DECL,
        &cin::spec(geo, samples_per_ray, true),
        &cin::Bindings { d_out: s("d_out"), dirs: s("dirs"), c_in: s("c_in") }.slices(),
    );
    let k_cinb =
        bind(&cinb::DECL, &cinb::spec(geo), &cinb::Bindings { c_din: s("c_din"), d_grads: s("d_grads") }.slices());
    let g = [kernels::groups_for(n, 64), 1, 1];
    let mut p = Program::record(&ctx, 8, false, |r| {
        r.dispatch(
            &k_head,
            head::Push {
                samples: n,
                d_stride: d_stride as u32,
                c_stride: c_stride as u32,
                medium_offset: m,
                // Ignored: the 0.5 the reference uses comes from the render parameters.
                fog_scale: 1.0,
                grid_offset: 0,
                grid: 2,
                fog_from_render_params: 1,
            }
            .bytes(),
            g,
        )?;
        r.dispatch(
            &k_cin,
            cin::Push { samples: n, d_stride: d_stride as u32, in_stride: in_stride as u32 }.bytes(),
            g,
        )?;
        r.dispatch(
            &k_headb,
            headb::Push {
                samples: n,
                d_stride: d_stride as u32,
                c_stride: c_stride as u32,
                medium_offset: m,
                grid_offset: 0,
                grid: 2,
            }
            .bytes(),
            g,
        )?;
        r.dispatch(
            &k_cinb,
            cinb::Push { samples: n, d_stride: d_stride as u32, in_stride: in_stride as u32 }.bytes(),
            g,
        )
    })
    .unwrap();
    p.run().unwrap();
    let samples = sc.get_f32("samples", n as usize * 10).unwrap();
    let ray_in = sc.get_f32("rays", rays as usize * 16).unwrap();
    let c_in = sc.get_f32("c_in", n as usize * in_stride).unwrap();
    let c_grads = sc.get_f32("c_grads", n as usize * c_stride).unwrap();
    let d_grads = sc.get_f32("d_grads", n as usize * d_stride).unwrap();
    let partials = sc.get_f32("partials", groups as usize * 8).unwrap();

    let pm = |k: usize| f64::from(params[m as usize + k]);
    let sigma_p = pm(0).exp();
    let cp = [sigmoid(pm(1)), sigmoid(pm(2)), sigmoid(pm(3))];
    let bg = [sigmoid(pm(4)), sigmoid(pm(5)), sigmoid(pm(6))];
    let (mut gpu, mut want) = (Vec::new(), Vec::new());
    let (mut gpu_b, mut want_b) = (Vec::new(), Vec::new());
    let mut sums = [0.0f64; 8];
    for si in 0..n as usize {
        let r = si / samples_per_ray as usize;
        let (sc_, dsc) = density(f64::from(d_out[si * d_stride]));
        gpu.extend_from_slice(&samples[si * 10 + 2..si * 10 + 10]);
        let c = &c_out[si * c_stride..si * c_stride + 3];
        want.extend_from_slice(&[
            sc_,
            f64::from(c[0]),
            f64::from(c[1]),
            f64::from(c[2]),
            0.5 * sigma_p,
            cp[0],
            cp[1],
            cp[2],
        ]);
        let sh = spherical_harmonics([f64::from(dirs[r * 4]), f64::from(dirs[r * 4 + 1]), f64::from(dirs[r * 4 + 2])]);
        gpu.extend_from_slice(&c_in[si * in_stride..(si + 1) * in_stride]);
        want.extend((0..geo as usize).map(|k| f64::from(d_out[si * d_stride + 1 + k])));
        want.extend_from_slice(&sh);
        want.push(0.0);
        let g = &sg[si * 8..si * 8 + 8];
        gpu_b.push(d_grads[si * d_stride]);
        want_b.push(f64::from(g[0]) * dsc);
        gpu_b.extend_from_slice(&d_grads[si * d_stride + 1..(si + 1) * d_stride]);
        want_b.extend((0..geo as usize).map(|k| f64::from(c_din[si * in_stride + k])));
        gpu_b.extend_from_slice(&c_grads[si * c_stride..(si + 1) * c_stride]);
        want_b.extend_from_slice(&[f64::from(g[1]), f64::from(g[2]), f64::from(g[3]), 0.0]);
        let mut d_sigma = f64::from(g[4]);
        let mut d_cp = [f64::from(g[5]), f64::from(g[6]), f64::from(g[7])];
        if si % samples_per_ray as usize == samples_per_ray as usize - 1 {
            let rgr = &rg[r * 8..r * 8 + 8];
            d_sigma += f64::from(rgr[0]);
            for c in 0..3 {
                d_cp[c] += f64::from(rgr[1 + c]);
                sums[4 + c] += f64::from(rgr[4 + c]) * bg[c] * (1.0 - bg[c]);
            }
            gpu.extend_from_slice(&ray_in[r * 16 + 5..r * 16 + 13]);
            want.extend_from_slice(&[0.5 * sigma_p, f64::INFINITY, cp[0], cp[1], cp[2], bg[0], bg[1], bg[2]]);
        }
        sums[0] += d_sigma * sigma_p;
        for c in 0..3 {
            sums[1 + c] += d_cp[c] * cp[c] * (1.0 - cp[c]);
        }
    }
    // The tail length is +inf on both sides; compare the rest.
    let (gpu, want): (Vec<f32>, Vec<f64>) =
        gpu.iter().zip(&want).filter(|(_, w)| w.is_finite()).map(|(a, b)| (*a, *b)).unzip();
    assert_close("field_head and colour input forward", &gpu, &want, 1e-5, 1e-6 * max_abs(&want));
    assert_close("field_head and colour input backward", &gpu_b, &want_b, 1e-5, 1e-6 * max_abs(&want_b));
    let total: Vec<f32> = (0..8).map(|k| (0..groups as usize).map(|w| partials[w * 8 + k]).sum()).collect();
    assert_close("medium and background gradient sums", &total, &sums, 1e-4, 1e-5 * max_abs(&sums));
    drop(p);
    drop((k_head, k_headb, k_cin, k_cinb));
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn the_field_medium_grid_matches_the_reference_forward_and_backward() {
    // Float atomics, the compare-and-swap fallback, and the deterministic mode's fixed point.
    let float = ContextOptions::default();
    let cas = ContextOptions { disable_float_atomics: true, ..Default::default() };
    for (opts, det) in [(float.clone(), false), (cas, false), (float, true)] {
        let Some(ctx) = testing::context(opts) else { return };
        if det && !ctx.caps().int64_atomics {
            continue;
        }
        let (spr, rays, grid) = (4u32, 40u32, 5u32);
        let n = spr * rays;
        let (go, m) = (128u32, 64u32);
        let mut rng = Lcg(17);
        let plane = grid * grid * grid;
        let np = 1024usize;
        let mut params = vec![0.0f32; np];
        for v in &mut params[go as usize..(go + plane) as usize] {
            *v = (-3.0 + 0.5 * rng.next_signed()) as f32;
        }
        // Airlight: global logits and offsets on planes 1..3.
        for c in 0..3 {
            params[m as usize + 1 + c] = (0.5 * rng.next_signed()) as f32;
        }
        for v in &mut params[(go + plane) as usize..(go + 4 * plane) as usize] {
            *v = (0.8 * rng.next_signed()) as f32;
        }
        let d_out: Vec<f32> = (0..n as usize * 16).map(|_| rng.next_signed() as f32).collect();
        let c_out = vec![0.5f32; n as usize * 4];
        let mut pos: Vec<f32> = (0..n * 3).map(|_| (0.5 + 0.5 * rng.next_signed()) as f32).collect();
        pos[0..3].copy_from_slice(&[1.0, 0.0, 1.0]);
        let sg: Vec<f32> = (0..n as usize * 8).map(|_| rng.next_signed() as f32).collect();
        let rg: Vec<f32> = (0..rays as usize * 8).map(|_| rng.next_signed() as f32).collect();
        let groups = kernels::groups_for(n, headb::WG);
        let mut sc = Scratch::new(
            &ctx,
            &[
                ("pos", u64::from(n) * 12),
                ("grads", np as u64 * 4),
                ("params", np as u64 * 4),
                ("d_out", (d_out.len() * 4) as u64),
                ("c_out", (c_out.len() * 4) as u64),
                ("samples", u64::from(n) * 40),
                ("rays", u64::from(rays) * 64),
                ("sg", (sg.len() * 4) as u64),
                ("rg", (rg.len() * 4) as u64),
                ("c_grads", (c_out.len() * 4) as u64),
                ("d_grads", (d_out.len() * 4) as u64),
                ("partials", u64::from(groups) * 32),
                ("render_params", 16),
                ("acc", (np as u64 + 1) * ftf::ELEMENT_BYTES),
            ],
        )
        .unwrap();
        for (name, data) in [
            ("pos", &pos),
            ("grads", &vec![0.0; np]),
            ("params", &params),
            ("d_out", &d_out),
            ("c_out", &c_out),
            ("sg", &sg),
            ("rg", &rg),
        ] {
            sc.put_f32(name, data).unwrap();
        }
        sc.put_u32("acc", &vec![0; 2 * np + 2]).unwrap();
        let s = |name| sc.slice(name);
        let kh = BoundKernel::new(
            &ctx,
            ctx.pipeline(&head::DECL, &head::spec(spr, MediumKind::Field)).unwrap(),
            &head::Bindings {
                d_out: s("d_out"),
                c_out: s("c_out"),
                params: s("params"),
                samples: s("samples"),
                rays: s("rays"),
                pos: s("pos"),
                render_params: s("render_params"),
            }
            .slices(),
            "h",
        )
        .unwrap();
        let kb = BoundKernel::new(
            &ctx,
            ctx.pipeline(headb::decl(ctx.caps().float32_atomic_add, det), &headb::spec(spr, MediumKind::Field))
                .unwrap(),
            &headb::Bindings {
                d_out: s("d_out"),
                sample_grads: s("sg"),
                ray_grads: s("rg"),
                params: s("params"),
                c_grads: s("c_grads"),
                d_grads: s("d_grads"),
                partials: s("partials"),
                pos: s("pos"),
                grads: s(if det { "acc" } else { "grads" }),
            }
            .slices(),
            "b",
        )
        .unwrap();
        let convert = BoundKernel::new(
            &ctx,
            ctx.pipeline(&ftf::DECL, &[ftf::WG as i32]).unwrap(),
            &ftf::Bindings { acc: s("acc"), grads: s("grads") }.slices(),
            "ftf",
        )
        .unwrap();
        let g = [kernels::groups_for(n, 64), 1, 1];
        let mut p = Program::record(&ctx, 4, false, |r| {
            r.dispatch(
                &kh,
                head::Push {
                    samples: n,
                    d_stride: 16,
                    c_stride: 4,
                    medium_offset: m,
                    fog_scale: 1.0,
                    grid_offset: go,
                    grid,
                    fog_from_render_params: 0,
                }
                .bytes(),
                g,
            )?;
            r.dispatch(
                &kb,
                headb::Push { samples: n, d_stride: 16, c_stride: 4, medium_offset: m, grid_offset: go, grid }.bytes(),
                g,
            )?;
            if det {
                let count = np as u32;
                r.dispatch(&convert, ftf::Push { count }.bytes(), [kernels::groups_for(count, ftf::WG), 1, 1])?;
            }
            Ok(())
        })
        .unwrap();
        p.run().unwrap();
        let samples = sc.get_f32("samples", n as usize * 10).unwrap();
        let ray_in = sc.get_f32("rays", rays as usize * 16).unwrap();
        let grads = sc.get_f32("grads", np).unwrap();
        let values: Vec<f64> = params[go as usize..].iter().map(|&v| f64::from(v)).collect();
        let logits = [1, 2, 3].map(|c| f64::from(params[m as usize + c]));
        let (mut gpu, mut want) = (Vec::new(), Vec::new());
        let (mut gpu_cp, mut want_cp) = (Vec::new(), Vec::new());
        let mut want_grads = vec![0.0f64; np];
        for si in 0..n as usize {
            let u = [0, 1, 2].map(|a| f64::from(pos[si * 3 + a]));
            let sigma = medium_log_sigma(grid, &values, u).exp();
            let cp = medium_airlight(grid, &values, logits, u);
            gpu.push(samples[si * 10 + 6]);
            want.push(sigma);
            gpu_cp.extend_from_slice(&samples[si * 10 + 7..si * 10 + 10]);
            want_cp.extend_from_slice(&cp);
            let mut d = f64::from(sg[si * 8 + 4]);
            let mut d_cp = [0, 1, 2].map(|c| f64::from(sg[si * 8 + 5 + c]));
            if si % spr as usize == spr as usize - 1 {
                let r = si / spr as usize;
                gpu.push(ray_in[r * 16 + 5]);
                want.push(sigma);
                d += f64::from(rg[r * 8]);
                for c in 0..3 {
                    d_cp[c] += f64::from(rg[r * 8 + 1 + c]);
                }
            }
            for k in 0..8 {
                let (idx, w) = medium_grid_corner(grid, u, k);
                want_grads[(go + idx) as usize] += w * d * sigma;
                for c in 0..3 {
                    want_grads[(go + (1 + c as u32) * plane + idx) as usize] += w * d_cp[c] * cp[c] * (1.0 - cp[c]);
                }
            }
        }
        assert_close("field medium sigma_p", &gpu, &want, 1e-5, 1e-9);
        assert_close("field medium airlight c_p(x)", &gpu_cp, &want_cp, 1e-5, 1e-7);
        assert_close("field medium grid gradients", &grads, &want_grads, 1e-4, 1e-5 * max_abs(&want_grads));
        drop(p);
        drop((kh, kb, convert));
        testing::assert_no_validation_messages(&ctx);
    }
}

#[test]
fn occupancy_update_places_a_point_in_every_cell_and_folds_density_into_the_grid() {
    use scatternerf::kernels::occupancy_update as occ;
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let res = 6u32;
    let cells = res.pow(3) as usize;
    let d_stride = 4u32;
    // All cells in one chunk, and in chunks of 100 (the last one short), as a grid of more
    // cells than a batch has rows is updated.
    for rows in [cells as u32, 100] {
        let mut sc = Scratch::new(
            &ctx,
            &[
                ("positions", u64::from(rows) * 12),
                ("density_out", u64::from(rows) * u64::from(d_stride) * 4),
                ("grid", cells as u64 * 4),
                ("state", 64),
            ],
        )
        .unwrap();
        let mut rng = Lcg(17);
        let raw: Vec<f32> = (0..cells * d_stride as usize).map(|_| 12.0 * rng.next_signed() as f32).collect();
        let old: Vec<f32> = (0..cells).map(|_| 40.0 * rng.next_signed().abs() as f32).collect();
        let b = occ::Bindings {
            positions: sc.slice("positions"),
            density_out: sc.slice("density_out"),
            grid: sc.slice("grid"),
            optim_state: sc.slice("state"),
        };
        let run = |mode, first: u32, count: u32| {
            let push = occ::Push { d_stride, warmup: 100, decay: occ::DECAY, salt: 0, first, count };
            let k =
                BoundKernel::new(&ctx, ctx.pipeline(&occ::DECL, &occ::spec(res, mode)).unwrap(), &b.slices(), "occ")
                    .unwrap();
            let mut p = Program::record(&ctx, 1, false, |r| {
                r.dispatch(&k, push.bytes(), [kernels::groups_for(count, occ::WG), 1, 1])
            })
            .unwrap();
            p.run().unwrap();
        };
        let chunks: Vec<(u32, u32)> = occ::chunks(cells as u32, rows).collect();
        assert_eq!(chunks.iter().map(|c| c.1).sum::<u32>(), cells as u32, "chunks {chunks:?}");
        for (step, filled) in [(99u32, false), (100, true)] {
            sc.put_u32("state", &[step, 0, 0, 0]).unwrap();
            sc.put_f32("grid", &old).unwrap();
            for &(first, count) in &chunks {
                run(occ::MODE_POINTS, first, count);
                let pos = sc.get_f32("positions", count as usize * 3).unwrap();
                for i in 0..count as usize {
                    let c = first as usize + i;
                    let v = [c % 6, (c / 6) % 6, c / 36];
                    for a in 0..3 {
                        let cell = (f64::from(pos[i * 3 + a]) * f64::from(res)).floor() as usize;
                        assert_eq!(cell, v[a], "cell {c} axis {a}: point {} outside its cell", pos[i * 3 + a]);
                    }
                }
                let rows_of_chunk = (first * d_stride) as usize..((first + count) * d_stride) as usize;
                sc.put_f32("density_out", &raw[rows_of_chunk]).unwrap();
                run(occ::MODE_UPDATE, first, count);
            }
            let grid = sc.get_f32("grid", cells).unwrap();
            let want: Vec<f64> = (0..cells)
                .map(|c| {
                    let decayed = f64::from(occ::DECAY) * f64::from(old[c]);
                    if filled {
                        decayed.max(density(f64::from(raw[c * d_stride as usize])).0)
                    } else {
                        f64::from(old[c])
                    }
                })
                .collect();
            assert_close(&format!("occupancy grid at step {step}, chunks of {rows}"), &grid, &want, 1e-5, 1e-6);
        }
    }
    testing::assert_no_validation_messages(&ctx);
}
