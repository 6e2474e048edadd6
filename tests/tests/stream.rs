//! A stream of frames through a ring in fixed memory: frames join a fitted session one at a
//! time, the oldest is dropped, each fit continues from the state before, every new frame is
//! dehazed better than its input, and nothing is created or allocated on the device after the
//! session was created: not by the first fit, its medium choice, the first dehaze, nor any
//! frame after. (Alone in its binary: the object counters are process-wide.)

use scatternerf::fit::gpu_scene::Capacity;
use scatternerf::fit::{BudgetPolicy, Control, Medium, Session};
use scatternerf::gpu::{self, ContextOptions};
use scatternerf::metrics::psnr;
use scatternerf::model::MediumKind;
use scatternerf::testing;

const RING: usize = 6;

/// Mean PSNR of frame `index` dehazed, and of its input, against its clear frame.
fn dehazed_vs_input(s: &mut Session, index: usize) -> (f64, f64) {
    let f = s.frame(index).unwrap().clone();
    let mut out = f.image.clone();
    s.dehaze(index, &mut |i, c| out.data[3 * i..3 * i + 3].copy_from_slice(&c)).unwrap();
    let clear = f.clear.as_ref().unwrap();
    (psnr(&out, clear), psnr(&f.image, clear))
}

#[test]
fn a_ring_streams_frames_in_fixed_memory_and_dehazes_each_as_it_arrives() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let clip = scatternerf_tests::street(RING as u32 + 10, 0.5, 2);
    let config = scatternerf_tests::short_fit(300, 2, 16, 24);
    let cap = Capacity::frames_of(RING as u32, 48, 32);
    let homogeneous = Medium::Fixed(MediumKind::Homogeneous);
    let mut s = Session::create(&ctx, cap, &config, homogeneous, BudgetPolicy::Exact).unwrap();
    s.set_ring(true);
    let (buffers, objects) = (gpu::buffers_allocated(), gpu::objects_created());
    for f in &clip.frames[..RING] {
        s.add_frame(f.clone()).unwrap();
    }
    let mut losses = Vec::new();
    s.fit(Some(120), 0.0, &mut |p| {
        losses.push(p.loss);
        Control::Continue
    })
    .unwrap();
    eprintln!("initial fit: losses {losses:.4?}");
    let cold = losses[0];
    let settled = scatternerf::stats::median(&mut losses[losses.len() - 6..].to_vec()).unwrap();
    dehazed_vs_input(&mut s, RING - 1);
    assert_eq!(gpu::objects_created(), objects, "the first fit and dehaze created Vulkan objects");
    let mut firsts = Vec::new();
    for (k, f) in clip.frames[RING..].iter().enumerate() {
        s.add_frame(f.clone()).unwrap();
        assert_eq!(s.frame_count(), RING);
        assert_eq!(s.frame(RING - 1).unwrap().stem, f.stem, "the newest frame is the last index");
        assert_eq!(s.frame(0).unwrap().stem, clip.frames[k + 1].stem, "the oldest was dropped");
        // Dehazed on arrival, before any refit: the fitted geometry and fog, its own pixels.
        let (dehazed, input) = dehazed_vs_input(&mut s, RING - 1);
        let mut first = None;
        s.fit(Some(10), 0.0, &mut |p| {
            first.get_or_insert(p.loss);
            losses.push(p.loss);
            Control::Continue
        })
        .unwrap();
        let first = first.unwrap();
        eprintln!("frame {}: dehazed {dehazed:.2} dB, input {input:.2} dB; first loss {first:.4}", f.stem);
        assert!(dehazed > input + 1.0, "frame {}: dehazed {dehazed:.2} dB vs input {input:.2} dB", f.stem);
        // Warm: the first submit after a new frame continues from the state before it.
        firsts.push(first);
    }
    // Warm: a fit after a new frame continues from the state before it. One batch's loss is
    // noisy (0.01 to 0.04 at the end of the first fit), so medians are compared.
    let warm = scatternerf::stats::median(&mut firsts.clone()).unwrap();
    eprintln!(
        "first loss after a new frame: median {warm:.4} ({firsts:.4?}); before: {settled:.4}; cold start {cold:.4}"
    );
    assert!(warm < 2.0 * settled && warm < 0.2 * cold, "first losses {firsts:?} vs {settled} before, {cold} cold");
    assert_eq!(gpu::objects_created(), objects, "streaming frames created Vulkan objects");
    assert_eq!(gpu::buffers_allocated(), buffers, "streaming frames allocated device buffers");
    assert!(s.frame(RING).is_none());
    drop(s);
    testing::assert_no_validation_messages(&ctx);
}
