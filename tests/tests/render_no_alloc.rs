//! Rendering after the fit reuses one recorded program: once anything has been rendered,
//! rendering more frames, at another fog scale or from a new camera creates no Vulkan object
//! and allocates no device memory; so does dehazing frames once one has been dehazed. (Alone in its binary: the object counter is process-wide.)

use scatternerf::data::synthetic::{self, SyntheticConfig};
use scatternerf::fit::{fit, Control, FitConfig};
use scatternerf::gpu::{self, ContextOptions};
use scatternerf::model::{FieldConfig, HashGridConfig};
use scatternerf::render::{fused, render_frame};
use scatternerf::testing;

#[test]
fn rendering_more_frames_fog_scales_and_cameras_creates_nothing() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig { width: 40, height: 24, frames: 4, ..Default::default() });
    let config = FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 4, features: 2, log2_table: 12, base_resolution: 8, max_resolution: 64 },
            width: 16,
            ..Default::default()
        },
        rays_per_step: 128,
        samples_per_ray: 16,
        steps: 10,
        ..Default::default()
    };
    let mut gpu = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap().gpu;
    let first = render_frame(&mut gpu, &scene.frames[0], 0, 1.0).unwrap();
    let before = gpu::objects_created();
    let again = render_frame(&mut gpu, &scene.frames[0], 0, 1.0).unwrap();
    for i in 1..scene.frames.len() {
        render_frame(&mut gpu, &scene.frames[i], i, 1.0).unwrap();
    }
    assert_eq!(gpu::objects_created(), before, "rendering at a known fog scale created Vulkan objects");
    assert_eq!(first.foggy.data, again.foggy.data, "the reused program renders the same image");
    // New fog scales and new cameras reuse the same program and the same camera slot.
    let dehazed = render_frame(&mut gpu, &scene.frames[1], 1, 0.0).unwrap();
    let dense = render_frame(&mut gpu, &scene.frames[1], 1, 3.0).unwrap();
    let f = &scene.frames[2];
    gpu.set_new_camera(&f.intrinsics, &f.pose).unwrap();
    let slot = gpu.new_camera_slot();
    let mut from_slot = vec![0.0f32; f.image.pixels() * 3];
    gpu.render_into(slot, 1.0, &mut |p, o| from_slot[p * 3..p * 3 + 3].copy_from_slice(&o.foggy)).unwrap();
    let mut moved = f.pose;
    moved[0][3] += 0.5;
    gpu.set_new_camera(&f.intrinsics, &moved).unwrap();
    gpu.render_into(slot, 2.0, &mut |_, o| assert!(o.foggy.iter().all(|v| v.is_finite()))).unwrap();
    assert_eq!(gpu::objects_created(), before, "a new fog scale or camera created Vulkan objects");
    // The fog scale takes effect (k = 0 removes the medium, k = 3 thickens it) and the new-camera
    // slot at a frame's pose renders that frame.
    assert!(dehazed.foggy.is_finite() && dehazed.foggy.data != dense.foggy.data);
    let at_frame = render_frame(&mut gpu, f, 2, 1.0).unwrap();
    let linear = scatternerf::data::image::RgbImage { width: f.image.width, height: f.image.height, data: from_slot };
    let linear =
        if config.color_space == scatternerf::data::color::ColorSpace::Linear { linear.to_srgb() } else { linear };
    assert_eq!(linear.data, at_frame.foggy.data, "the new-camera slot renders what the frame's slot renders");
    // Dehazing records its program once; dehazing every frame after that (with the renders it
    // needs of them) creates nothing either.
    let (fusion, method) = fused::fusion(&mut gpu, None).unwrap();
    assert_eq!(fusion.mode, scatternerf::reference::fusion::Mode::Fused, "the kernel runs (homogeneous fog)");
    let first = fused::dehaze_frame(&mut gpu, &scene.frames[0], 0, &fusion, method).unwrap();
    let before = gpu::objects_created();
    for i in (0..scene.frames.len()).rev() {
        let d = fused::dehaze_frame(&mut gpu, &scene.frames[i], i, &fusion, method).unwrap();
        assert!(d.image.is_finite() && d.mean_std.is_finite(), "frame {i}");
        if i == 0 {
            assert_eq!(d.image.data, first.image.data, "the same frame dehazes the same");
        }
    }
    assert_eq!(gpu::objects_created(), before, "dehazing frames created Vulkan objects");
    // Every render's GPU time is kept by kernel (report.json's render_kernel_ms): the encoding
    // and the networks ran in every render above.
    if ctx.caps().timestamps {
        let ms = |label: &str| gpu.render_timings().iter().find(|t| t.label == label).map(|t| (t.dispatches, t.ms));
        for label in ["hash_encode", "render_loss"] {
            let (dispatches, ms) = ms(label).unwrap_or_else(|| panic!("no render time kept for {label}"));
            assert!(dispatches > 0 && ms > 0.0 && ms.is_finite(), "{label}: {dispatches} dispatches, {ms} ms");
        }
        // The MLP kernels' names depend on the path the device measured faster.
        assert!(gpu.render_timings().iter().any(|t| t.label.starts_with("mlp_") && t.ms > 0.0), "no MLP render time");
    }
    drop(gpu);
    testing::assert_no_validation_messages(&ctx);
}
