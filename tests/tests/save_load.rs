//! A fitted scene saved to a file and loaded back renders bit-identical images; a corrupt,
//! truncated or foreign file is a clear error, never a crash.

use scatternerf::data::synthetic::{self, SyntheticConfig};
use scatternerf::fit::{fit, Control, FitConfig, SavedScene};
use scatternerf::gpu::ContextOptions;
use scatternerf::model::{FieldConfig, HashGridConfig};
use scatternerf::render::render_frame;
use scatternerf::testing;

/// A small field that fits in seconds.
fn small_config() -> FitConfig {
    FitConfig {
        field: FieldConfig {
            grid: HashGridConfig { levels: 6, features: 2, log2_table: 12, base_resolution: 8, max_resolution: 128 },
            width: 16,
            ..Default::default()
        },
        rays_per_step: 128,
        samples_per_ray: 16,
        ..Default::default()
    }
}

#[test]
fn saved_scenes_reload_bit_identically_and_bad_files_are_errors() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig { width: 48, height: 32, frames: 5, ..Default::default() });
    let config = FitConfig { steps: 20, ..small_config() };
    let fitted = fit(&ctx, &scene, &config, &mut |_| Control::Continue).unwrap();
    let mut gpu = fitted.gpu;
    let before = render_frame(&mut gpu, &scene.frames[1], 1, 0.5).unwrap();
    let saved = SavedScene::from_fit(&mut gpu, &scene).unwrap();
    drop(gpu);

    let dir = std::env::temp_dir().join(format!("snf-save-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scene.snf");
    saved.save(&path).unwrap();
    let loaded = SavedScene::load(&path).unwrap();
    assert_eq!(loaded, saved);
    let (mut gpu2, cams) = loaded.to_gpu(&ctx, &[]).unwrap();
    let after = render_frame(&mut gpu2, &cams.frames[1], 1, 0.5).unwrap();
    assert_eq!(before.foggy.data, after.foggy.data, "foggy render differs after reload");
    assert_eq!(before.clear.data, after.clear.data);
    assert_eq!(before.depth, after.depth);
    assert_eq!(before.transmission, after.transmission);
    drop(gpu2);

    let bytes = std::fs::read(&path).unwrap();
    for (what, bad, says) in [
        ("truncated", bytes[..bytes.len() / 2].to_vec(), "checksum"),
        ("empty", Vec::new(), "too short"),
        (
            "one flipped bit",
            {
                let mut b = bytes.clone();
                b[bytes.len() / 3] ^= 0x10;
                b
            },
            "checksum",
        ),
        ("foreign", b"PNG\x0d\x0a\x1a\x0a not a scene at all".to_vec(), "bad magic"),
    ] {
        std::fs::write(&path, &bad).unwrap();
        let e = SavedScene::load(&path).expect_err(what).to_string();
        assert!(e.contains("scene.snf") && e.contains(says), "{what}: wanted {says:?} in: {e}");
    }
    let e = SavedScene::load(&dir.join("missing.snf")).expect_err("missing").to_string();
    assert!(e.contains("missing.snf") && e.contains("not found"), "{e}");
    testing::assert_no_validation_messages(&ctx);
}

/// A loaded scene is render-only: its device plan holds no gradient, optimiser or backward
/// buffers and one frame's pixels, it renders a frame and a new camera to the bit as the
/// fitted session does, refuses to fit or take frames, and saving it gives back what was
/// loaded.
#[test]
fn a_loaded_scene_is_render_only_and_renders_what_was_fitted() {
    use scatternerf::error::Error;
    use scatternerf::fit::{BudgetPolicy, Medium, Session, Target};
    use scatternerf::model::MediumKind;
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let scene = synthetic::generate(&SyntheticConfig { width: 40, height: 24, frames: 6, ..Default::default() });
    let config = small_config();
    let medium = Medium::Fixed(MediumKind::Homogeneous);
    let mut fitted = Session::from_scene(&ctx, scene.clone(), &config, medium, BudgetPolicy::Exact).unwrap();
    fitted.fit(Some(12), 0.0, &mut |_| Control::Continue).unwrap();
    let saved = fitted.save().unwrap();
    let f = &scene.frames[3];
    let mut moved = f.pose;
    moved[1][3] += 0.3;
    let render = |s: &mut Session, target: Target<'_>, fog: f32| {
        let mut out = Vec::new();
        s.render(target, fog, &mut |p| out.push((p.index, p.out.foggy, p.out.clear, p.z_depth))).unwrap();
        out
    };
    let frame_fitted = render(&mut fitted, Target::Frame(2), 1.0);
    let camera_fitted = render(&mut fitted, Target::Camera(&f.intrinsics, &moved), 2.0);
    let full = fitted.memory_plan().total_bytes();

    let mut loaded = Session::load(&ctx, &saved, &[]).unwrap();
    let plan = loaded.memory_plan();
    let size_in = |plan: &scatternerf::gpu::MemoryPlan, name: &str| {
        plan.items().iter().find(|b| b.name == name).map(|b| b.size).unwrap()
    };
    let size = |name: &str| size_in(plan, name);
    let training = [
        "field.grads",
        "field.adam_m",
        "field.adam_v",
        "field.head_partials",
        "optim.norm_partials",
        "density.d_input",
        "density.act_grads",
        "density.wgrad_partials",
        "color.d_input",
        "color.act_grads",
        "color.wgrad_partials",
    ];
    for name in training {
        assert!(size(name) <= 256, "{name}: {} bytes in a render-only scene", size(name));
    }
    let frame_px = u64::from(f.image.width * f.image.height);
    assert_eq!(size("data.pixels"), frame_px * 4, "one frame's pixels, not the {} frames'", scene.frames.len());
    assert_eq!(size("field.params"), size_in(fitted.memory_plan(), "field.params"));
    // Every byte the training buffers and the other frames' pixels took is gone, and nothing
    // grew in their place.
    let dropped: u64 = training.iter().map(|n| size_in(fitted.memory_plan(), n) - size(n)).sum::<u64>()
        + ["data.pixels", "data.depth", "dehaze.surfaces"]
            .iter()
            .map(|n| size_in(fitted.memory_plan(), n) - size(n))
            .sum::<u64>();
    let small = plan.total_bytes();
    assert!(dropped > 0 && small + dropped <= full, "render-only {small} B + {dropped} B dropped vs fitted {full} B");
    println!("device memory: fitted {full} B, render-only {small} B");

    assert_eq!(render(&mut loaded, Target::Frame(2), 1.0), frame_fitted, "the loaded scene renders the frame");
    assert_eq!(
        render(&mut loaded, Target::Camera(&f.intrinsics, &moved), 2.0),
        camera_fitted,
        "the loaded scene renders a new camera at another fog scale"
    );
    assert!(matches!(loaded.fit(Some(1), 0.0, &mut |_| Control::Continue), Err(Error::State(_))));
    assert!(matches!(loaded.add_frame(scene.frames[0].clone()), Err(Error::State(_))));
    assert!(matches!(loaded.gpu().snapshot(), Err(Error::State(_))));
    assert!(matches!(loaded.gpu().run_steps(true, None), Err(Error::State(_))));
    assert_eq!(loaded.save().unwrap(), saved, "saving a loaded scene gives back what was loaded");
    drop((fitted, loaded));
    testing::assert_no_validation_messages(&ctx);
}
