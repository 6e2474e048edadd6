//! `render_surface` and `dehaze_fused` against the f64 reference (`reference::fusion::surface`
//! and `dehaze_pixel`), on a street of four cameras (one with lens distortion) that look at a
//! wall through fog past a pillar that hides part of it from some of them, with a sky that
//! has no surface, depth holes, fitted surfaces that disagree with the measured ones, and
//! noisy 8-bit frames; in every mode (the fusion through the homogeneous fog and through the
//! views' rendered transmissions and through a height fog), both compositing spaces.
//!
//! Tolerance: the kernel works in f32 (a few hundred operations per view), the reference in
//! f64 on the same f32 inputs: colours within 2e-3 + 1e-3 relative, standard deviations within
//! 1e-2 relative. The fusion's tests are thresholds (occlusion, footprint, consistency): a
//! value within f32 rounding of one can flip a view in or out, so at most 0.5% of the pixels
//! may differ (measured: none here); an error in the method moves most of them.

use scatternerf::data::camera::{ray, Distortion, Intrinsics, Pose};
use scatternerf::data::color::srgb_to_linear;
use scatternerf::gpu::{Arena, BoundKernel, BufferKind, ContextOptions, MemoryPlan, Program};
use scatternerf::kernels::dehaze_fused::{self as df, Fusion};
use scatternerf::kernels::render_loss::{RAY_IN, RAY_OUT};
use scatternerf::kernels::render_surface as rs;
use scatternerf::kernels::sample_rays::{camera_words, render_params, CAM};
use scatternerf::kernels::{groups_for, PushConstants};
use scatternerf::reference::fusion::{dehaze_pixel, fitted_surface_fused, surface, Mode, NoiseModel, PathMedium, View};
use scatternerf::reference::height_fog::HeightProfile;
use scatternerf::testing::{self, Lcg};

const W: u32 = 48;
const H: u32 = 32;
const VIEWS: usize = 4;
const SIGMA: f64 = 0.04;
const AIRLIGHT: [f64; 3] = [0.8, 0.82, 0.85];

fn u(rng: &mut Lcg) -> f64 {
    0.5 * (rng.next_signed() + 1.0)
}

/// The cameras, rounded to f32 as the kernel reads them.
fn cameras() -> Vec<(Intrinsics, Pose)> {
    (0..VIEWS)
        .map(|k| {
            let distortion = (k == 2).then_some(Distortion { k1: 0.05, k2: -0.01, p1: 0.001, p2: 0.0 });
            let intr = Intrinsics { width: W, height: H, fx: 40.0, fy: 40.0, cx: 24.0, cy: 16.0, distortion };
            let yaw = 0.04 * (k as f64 - 1.5);
            let (c, s) = (yaw.cos(), yaw.sin());
            let q = |v: f64| f64::from(v as f32);
            let pose = [
                [q(c), 0.0, q(s), q(0.4 * k as f64)],
                [0.0, 1.0, 0.0, 0.0],
                [q(-s), 0.0, q(c), -4.0 * k as f64],
                [0.0, 0.0, 0.0, 1.0],
            ];
            (intr, pose)
        })
        .collect()
}

/// The distance along a ray to the street: a wall at z = -40, a pillar (the plane z = -20 for
/// 1 <= x <= 3) in front of part of it, nothing above y = 3 (the sky).
fn hit(o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
    let at = |t: f64| [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
    let pillar = (-20.0 - o[2]) / d[2];
    if pillar > 0.0 && (1.0..=3.0).contains(&at(pillar)[0]) && at(pillar)[1] < 3.0 {
        return Some((pillar, [0.9, 0.3, 0.2]));
    }
    let wall = (-40.0 - o[2]) / d[2];
    let x = at(wall);
    (x[1] < 3.0).then(|| (wall, [0, 1, 2].map(|c| 0.5 + 0.4 * (0.7 * x[0] + 0.5 * x[1] + c as f64).sin())))
}

/// Per view: RGBA8 pixels, z-depth (0 = hole), surfaces (distance, std, rendered
/// transmission) and the reference's decoded image.
struct Street {
    pixels: Vec<u32>,
    depth: Vec<f32>,
    surfaces: Vec<f32>,
    decoded: Vec<Vec<f32>>,
}

fn street(cams: &[(Intrinsics, Pose)], linear: bool, rng: &mut Lcg) -> Street {
    let n = (W * H) as usize;
    let mut s = Street { pixels: Vec::new(), depth: Vec::new(), surfaces: Vec::new(), decoded: Vec::new() };
    let encode = |v: f64| if linear { scatternerf::data::color::linear_to_srgb(v) } else { v };
    let decode = |b: u32| {
        let v = f64::from(b) / 255.0;
        (if linear { srgb_to_linear(v) } else { v }) as f32
    };
    for (intr, pose) in cams {
        let mut decoded = vec![0.0f32; n * 3];
        for i in 0..n {
            let r = ray(intr, pose, (i as u32 % W) as f64 + 0.5, (i as u32 / W) as f64 + 0.5);
            let (t, j) = hit(r.origin, r.dir).unwrap_or((f64::INFINITY, [0.0; 3]));
            let l = (-SIGMA * t).exp();
            let mut rgba = 255u32 << 24;
            for c in 0..3 {
                let v = j[c] * l + AIRLIGHT[c] * (1.0 - l) + 0.01 * rng.next_signed();
                let b = (encode(v.clamp(0.0, 1.0)) * 255.0).round() as u32;
                rgba |= b << (8 * c);
                decoded[i * 3 + c] = decode(b);
            }
            s.pixels.push(rgba);
            // Holes at random; fitted surfaces off by up to 4%, some not opaque.
            let measured = (t.is_finite() && u(rng) > 0.1).then_some(t);
            s.depth.push(measured.map_or(0.0, |t| (t / r.z_to_distance) as f32));
            let fitted = if t.is_finite() { t * (1.0 + 0.04 * rng.next_signed()) } else { 80.0 };
            // Sky pixels too may carry an opaque fitted surface (their observation is the
            // airlight: kept as observed).
            let opacity = if u(rng) > 0.2 { 0.9 } else { 0.3 };
            let (d, sd) = surface(measured.map(|t| f64::from(t as f32)), f64::from(fitted as f32), opacity);
            // The render's transmission: its own fog (20% off the true one) to its own surface,
            // nothing through where it sees none.
            let rendered = if t.is_finite() { (-1.2 * SIGMA * fitted).exp() } else { 0.0 };
            s.surfaces.extend([d as f32, sd as f32, rendered as f32]);
        }
        s.decoded.push(decoded);
    }
    s
}

fn noise() -> NoiseModel {
    NoiseModel {
        observation: 0.01,
        optical_depth_rel: 0.1,
        airlight: 0.004,
        resampling: 0.5,
        render: 0.1,
        occlusion_rel: 0.05,
        max_footprint_ratio: 1.5,
        min_transmission: 1e-3,
        consistency_sigmas: 2.5,
        misregistration: 0.8,
        blend: 0.15,
    }
}

#[test]
fn dehaze_fused_matches_the_reference_in_every_mode() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let cams = cameras();
    let n = (W * H) as usize;
    for linear in [true, false] {
        let mut rng = Lcg(if linear { 11 } else { 12 });
        let st = street(&cams, linear, &mut rng);
        let mut plan = MemoryPlan::new();
        let mut add = |name: &str, bytes: usize| plan.add(name, bytes as u64, BufferKind::Storage).unwrap();
        let ids = [
            add("cameras", VIEWS * CAM * 4),
            add("pixels", VIEWS * n * 4),
            add("depth", VIEWS * n * 4),
            add("surfaces", VIEWS * n * rs::SURFACE * 4),
            add("target", n * rs::TARGET * 4),
            add("params", df::PARAMS_BYTES as usize),
            add("out", n * df::OUT * 4),
        ];
        let staging = plan.add("staging", 1 << 20, BufferKind::Staging).unwrap();
        let mut arena = Arena::new(&ctx, plan, 64 << 20).unwrap();
        let sl: Vec<_> = ids.iter().map(|&id| arena.slice(id)).collect();
        let words: Vec<f32> =
            cams.iter().enumerate().flat_map(|(k, (i, p))| camera_words(i, p, (k * n) as u32)).collect();
        arena.upload_f32(staging, sl[0], &words).unwrap();
        arena.upload(staging, sl[1], &st.pixels.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
        arena.upload_f32(staging, sl[2], &st.depth).unwrap();
        arena.upload_f32(staging, sl[3], &st.surfaces).unwrap();
        let bindings = df::Bindings {
            cameras: sl[0],
            pixels: sl[1],
            depth: sl[2],
            surfaces: sl[3],
            target: sl[4],
            params: sl[5],
            out: sl[6],
        };
        let kernel = BoundKernel::new(
            &ctx,
            ctx.pipeline(&df::DECL, &df::spec(linear)).unwrap(),
            &bindings.slices(),
            "dehaze_fused",
        )
        .unwrap();
        let push = df::Push { count: n as u32 };
        let mut prog = Program::record(&ctx, 1, false, |rec| {
            rec.dispatch(&kernel, push.bytes(), [groups_for(n as u32, df::WG), 1, 1])
        })
        .unwrap();

        let field = |f: usize| -> Vec<Vec<f32>> {
            (0..VIEWS).map(|k| (0..n).map(|i| st.surfaces[rs::SURFACE * (k * n + i) + f]).collect()).collect()
        };
        let (distances, stds, transmissions) = (field(0), field(1), field(2));
        let measured: Vec<Vec<bool>> =
            (0..VIEWS).map(|k| (0..n).map(|i| st.depth[k * n + i] > 0.0).collect()).collect();
        fn views_of<'a>(
            cams: &'a [(Intrinsics, Pose)],
            decoded: &'a [Vec<f32>],
            fields: [&'a [Vec<f32>]; 3],
            measured: &'a [Vec<bool>],
        ) -> Vec<View<'a>> {
            (0..VIEWS)
                .map(|k| View {
                    intrinsics: &cams[k].0,
                    pose: &cams[k].1,
                    image: Some(&decoded[k]),
                    distance: &fields[0][k],
                    measured: &measured[k],
                    distance_std: &fields[1][k],
                    transmission: &fields[2][k],
                })
                .collect()
        }
        let fields = [distances.as_slice(), stds.as_slice(), transmissions.as_slice()];
        let views = views_of(&cams, &st.decoded, fields, &measured);
        let airlight = AIRLIGHT.map(|v| f64::from(v as f32));
        let homogeneous = PathMedium::Homogeneous { sigma_p: f64::from(SIGMA as f32), airlight };
        let rendered = PathMedium::Rendered { airlight };
        // Values f32 holds exactly; the street spans heights -16..3, e^2 at the bottom.
        let profile = HeightProfile { up: [0.0, 1.0, 0.0], base: 0.5, scale: 8.0 };
        let height = PathMedium::Height { sigma_p: f64::from(SIGMA as f32), profile, airlight };
        // With fitted_surfaces (a clip whose depth is the fit's prior) the fitted surfaces the
        // reference fuses count as measured, whatever the sensor saw.
        let surfaced: Vec<Vec<bool>> = (0..VIEWS)
            .map(|k| (0..n).map(|i| fitted_surface_fused(&views[k], i, &homogeneous, &noise())).collect())
            .collect();
        let views_fitted = views_of(&cams, &st.decoded, fields, &surfaced);
        let (mut pixels, mut differing, mut multi_view, mut shrunk) = (0usize, 0usize, 0usize, 0usize);
        let mut fused_by_path = [0.0f64; 3];
        let (mut kept_as_airlight, mut holes_fused) = (0usize, 0usize);
        let mut unmeasured_fused = [0usize; 2];
        for (mode, sigma_p, medium, fitted_surfaces) in [
            (Mode::Fused, Some(SIGMA), &homogeneous, false),
            (Mode::Fused, None, &rendered, false),
            (Mode::Fused, Some(SIGMA), &height, false),
            (Mode::Fused, Some(SIGMA), &homogeneous, true),
            (Mode::PerPixel, Some(SIGMA), &homogeneous, false),
            (Mode::AsIs, Some(SIGMA), &homogeneous, false),
        ] {
            let views = if fitted_surfaces { &views_fitted } else { &views };
            let path = match medium {
                PathMedium::Homogeneous { .. } => 0,
                PathMedium::Rendered { .. } => 1,
                PathMedium::Height { .. } => 2,
            };
            let height = matches!(medium, PathMedium::Height { .. }).then_some(profile);
            let fusion = Fusion { mode, sigma_p, height, airlight: AIRLIGHT, noise: noise(), fitted_surfaces };
            for target in 0..VIEWS {
                // The target's clear render and transmission: anything, the kernel only reads them.
                let tgt: Vec<f32> = (0..n * rs::TARGET).map(|_| u(&mut rng) as f32).collect();
                arena.upload_f32(staging, sl[4], &tgt).unwrap();
                arena.upload(staging, sl[5], &df::params(target as u32, 0, VIEWS as u32, &fusion)).unwrap();
                prog.run().unwrap();
                let out = arena.download_f32(staging, sl[6], n * df::OUT).unwrap();
                for i in 0..n {
                    let g = &out[i * df::OUT..(i + 1) * df::OUT];
                    assert!(g.iter().all(|v| v.is_finite()), "{mode:?} view {target} pixel {i}: {g:?}");
                    let render = [0, 1, 2].map(|c| f64::from(tgt[i * 4 + c]));
                    let want = dehaze_pixel(
                        views,
                        target,
                        i,
                        render,
                        f64::from(tgt[i * 4 + 3]),
                        airlight,
                        medium,
                        &noise(),
                        mode,
                    );
                    if mode == Mode::Fused && want.fused && !fitted_surfaces {
                        fused_by_path[path] += want.color[0];
                    }
                    // Pixels the sensor missed, fused through the homogeneous fog, by fitted_surfaces.
                    if mode == Mode::Fused && path == 0 && want.fused && !measured[target][i] {
                        unmeasured_fused[usize::from(fitted_surfaces)] += 1;
                    }
                    let close = (0..3)
                        .all(|c| (f64::from(g[c]) - want.color[c]).abs() <= 2e-3 + 1e-3 * want.color[c].abs())
                        && (f64::from(g[3]) - want.std).abs() <= 1e-2 * want.std + 1e-7
                        && g[4] as u32 == want.views
                        && (g[5] > 0.5) == want.fused
                        && (f64::from(g[6]) - want.observed).abs() <= 2e-3;
                    pixels += 1;
                    if !close {
                        differing += 1;
                        eprintln!("{mode:?} linear {linear} view {target} pixel {i}: GPU {g:?} vs reference {want:?}");
                    }
                    multi_view += usize::from(want.views >= 2);
                    shrunk += usize::from(want.observed > 0.02 && want.observed < 0.98);
                    holes_fused += usize::from(want.fused && !measured[target][i] && !fitted_surfaces);
                    let obs = [0, 1, 2].map(|c| f64::from(st.decoded[target][i * 3 + c]));
                    kept_as_airlight += usize::from(
                        mode == Mode::Fused
                            && path == 0
                            && !want.fused
                            && distances[target][i] > 0.0
                            && want.color == obs,
                    );
                }
            }
        }
        assert!(differing * 200 <= pixels, "{differing} of {pixels} pixels differ from the reference");
        // Not vacuous either: some outputs were moved part of the way to the observation.
        assert!(shrunk > 20, "only {shrunk} pixels shrunk part of the way toward the observation");
        // Not a vacuous comparison: most measured pixels were seen by several views.
        assert!(multi_view * 3 > n * VIEWS / 2, "only {multi_view} pixels fused two or more views");
        // The sensor's holes amid measured pixels were fused (reference::fusion::hole_surface).
        assert!(holes_fused > 50, "only {holes_fused} holes fused");
        // And with fitted_surfaces the fitted surfaces were fused where no measurement is near
        // (the sky's opaque ones among them), not only the holes amid measured pixels.
        let [holes, fitted] = unmeasured_fused;
        assert!(fitted > holes + 20, "with fitted surfaces {fitted} unmeasured pixels fused, without {holes}");
        // And the sky's fitted surfaces reached the airlight test.
        assert!(kept_as_airlight > 20, "only {kept_as_airlight} pixels kept as the airlight");
        // And the paths are told apart (the rendered fog is 20% denser than the true one, the
        // height fog denser below the cameras and thinner above).
        let [h, r, z] = fused_by_path;
        assert!((h - r).abs() > 1e-3 * h, "the rendered path fused as the homogeneous one: {h} vs {r}");
        assert!((h - z).abs() > 1e-3 * h, "the height fog fused as the homogeneous one: {h} vs {z}");
        eprintln!("linear {linear}: {differing} of {pixels} pixels differ; {multi_view} fused from 2+ views; unmeasured fused {unmeasured_fused:?}");
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn render_surface_keeps_each_frames_surface_and_the_last_cameras_render() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let (w, h) = (8u32, 4u32);
    let n = (w * h) as usize;
    let rays = 40u32; // more rays than pixels: the chunk's tail must write nothing
    let intr = Intrinsics { width: w, height: h, fx: 8.0, fy: 8.0, cx: 4.0, cy: 2.0, distortion: None };
    let pose: Pose = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    // Frame 0 at pixel 5 of the buffers, then the new-camera slot (index 1).
    let words: Vec<f32> = [camera_words(&intr, &pose, 5), camera_words(&intr, &pose, 0)].concat();
    let mut rng = Lcg(3);
    let mut ray_in = vec![0.0f32; rays as usize * RAY_IN];
    let mut ray_out = vec![0.0f32; rays as usize * RAY_OUT];
    for r in 0..rays as usize {
        ray_in[r * RAY_IN + 4] = match r % 4 {
            0 => -1.0,
            _ => (2.0 + 30.0 * u(&mut rng)) as f32,
        };
        for k in 0..RAY_OUT {
            ray_out[r * RAY_OUT + k] = u(&mut rng) as f32;
        }
        ray_out[r * RAY_OUT + 6] = (2.0 + 30.0 * u(&mut rng)) as f32;
    }
    let mut plan = MemoryPlan::new();
    let mut add = |name: &str, bytes: usize| plan.add(name, bytes as u64, BufferKind::Storage).unwrap();
    let ids = [
        add("cameras", 2 * CAM * 4),
        add("rays", ray_in.len() * 4),
        add("ray_out", ray_out.len() * 4),
        add("render_params", 16),
        add("surfaces", (n + 5) * rs::SURFACE * 4),
        add("target", rays as usize * rs::TARGET * 4),
    ];
    let staging = plan.add("staging", 1 << 20, BufferKind::Staging).unwrap();
    let mut arena = Arena::new(&ctx, plan, 64 << 20).unwrap();
    let sl: Vec<_> = ids.iter().map(|&id| arena.slice(id)).collect();
    arena.upload_f32(staging, sl[0], &words).unwrap();
    arena.upload_f32(staging, sl[1], &ray_in).unwrap();
    arena.upload_f32(staging, sl[2], &ray_out).unwrap();
    let bindings = rs::Bindings {
        cameras: sl[0],
        rays: sl[1],
        ray_out: sl[2],
        render_params: sl[3],
        surfaces: sl[4],
        target: sl[5],
    };
    let kernel = BoundKernel::new(
        &ctx,
        ctx.pipeline(&rs::DECL, &[rs::WG as i32]).unwrap(),
        &bindings.slices(),
        "render_surface",
    )
    .unwrap();
    let push = rs::Push { rays, frames: 1 };
    let mut prog =
        Program::record(&ctx, 1, false, |rec| rec.dispatch(&kernel, push.bytes(), [groups_for(rays, rs::WG), 1, 1]))
            .unwrap();
    let sentinel = vec![-7.0f32; (n + 5) * rs::SURFACE];
    let blank = vec![-7.0f32; rays as usize * rs::TARGET];
    // depth_prior: the frame's depth is the fit's prior (read from its haze), not a measurement.
    for (camera, first, depth_prior) in [(0u32, 0u32, false), (0, 20, false), (1, 0, false), (0, 0, true)] {
        arena.upload_f32(staging, sl[4], &sentinel).unwrap();
        arena.upload_f32(staging, sl[5], &blank).unwrap();
        arena.upload(staging, sl[3], &render_params(camera, first, 1.0, depth_prior)).unwrap();
        prog.run().unwrap();
        let surfaces = arena.download_f32(staging, sl[4], sentinel.len()).unwrap();
        let target = arena.download_f32(staging, sl[5], blank.len()).unwrap();
        for r in 0..rays as usize {
            let (p, o) = (first as usize + r, &ray_out[r * RAY_OUT..]);
            if p >= n {
                // Beyond the camera's pixels: nothing written.
                if p < rays as usize {
                    assert_eq!(&target[p * 4..p * 4 + 4], &[-7.0; 4], "target past the camera's pixels");
                }
                continue;
            }
            assert_eq!(&target[p * 4..p * 4 + 4], &[o[3], o[4], o[5], o[7]], "camera {camera} pixel {p}: target");
            let k = rs::SURFACE;
            let got = &surfaces[(5 + p) * k..(5 + p) * k + k];
            if camera == 1 {
                assert_eq!(got, &[-7.0; 3], "the new-camera slot has no surfaces");
                continue;
            }
            let m = f64::from(ray_in[r * RAY_IN + 4]);
            let (d, sd) = surface((m > 0.0 && !depth_prior).then_some(m), f64::from(o[6]), f64::from(o[8]));
            assert!(
                (f64::from(got[0]) - d).abs() <= 1e-6 * d && (f64::from(got[1]) - sd).abs() <= 1e-5 * sd + 1e-7,
                "pixel {p}: GPU {got:?} vs reference ({d}, {sd})"
            );
            assert_eq!(got[2], o[7], "pixel {p}: the render's transmission");
        }
        // Pixels of the buffer outside the chunk stay untouched.
        assert_eq!(&surfaces[..5 * rs::SURFACE], &[-7.0; 5 * rs::SURFACE], "the pixels before the frame's");
    }
    testing::assert_no_validation_messages(&ctx);
}
