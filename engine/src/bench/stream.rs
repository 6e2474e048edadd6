//! A stream of frames at a camera rate, as a car's stack feeds them: each new frame joins a
//! ring of the newest frames in fixed memory ([`Session::set_ring`]), is dehazed at once with
//! the fitted geometry and fog (before any refit), then the fit continues for a fixed short step
//! budget. Measured per frame: the seconds of each part and the dehazed error against the clear
//! frame (with the input's and the dark channel prior's); at checkpoints, a fit from scratch on
//! the ring's frames for the first fit's budget, dehazing the same frame, for the error and time
//! a refit would give. The frames carry the dehaze bench's sensor noise and depth conditions.

use super::dehaze::{fog_model, SENSOR_NOISE};
use crate::data::color::ColorSpace;
use crate::data::scene::Split;
use crate::data::synthetic::{add_sensor_noise, generate, DepthCondition, SyntheticConfig};
use crate::data::Scene;
use crate::error::Result;
use crate::fit::gpu_scene::Capacity;
use crate::fit::{BudgetPolicy, Control, FitConfig, Medium, Session};
use crate::gpu::Context;
use crate::metrics::psnr;
use std::sync::Arc;
use std::time::Instant;

/// What the stream is.
#[derive(Debug, Clone, Copy)]
pub struct StreamConfig {
    /// Frames in the clip.
    pub frames: u32,
    /// Frames the ring holds.
    pub ring: u32,
    /// Frame size.
    pub size: (u32, u32),
    /// Metres between frames (0.5: 15 m/s at 30 frames/s).
    pub spacing: f64,
    /// Fog name (light, moderate, dense, ground: [`fog_model`]).
    pub fog: &'static str,
    /// What the depth sensor gives.
    pub depth: DepthCondition,
    /// Which values the generator composites the fog on.
    pub color_space: ColorSpace,
    /// Steps of the first fit, on the first `ring` frames (and of each fit from scratch).
    pub first_steps: u32,
    /// Steps after each new frame.
    pub steps_per_frame: u32,
    /// A fit from scratch every this many frames (0: none).
    pub checkpoint_every: u32,
    /// Seed of the street.
    pub seed: u64,
}

impl Default for StreamConfig {
    fn default() -> Self {
        StreamConfig {
            frames: 300,
            ring: 20,
            size: (64, 40),
            spacing: 0.5,
            fog: "moderate",
            depth: DepthCondition::Exact,
            color_space: ColorSpace::Linear,
            first_steps: 200,
            steps_per_frame: 10,
            checkpoint_every: 30,
            seed: 1,
        }
    }
}

/// One streamed frame.
#[derive(Debug, Clone)]
pub struct Row {
    /// Its index in the clip.
    pub frame: u32,
    /// Seconds to add it (copy and upload).
    pub add_s: f64,
    /// Seconds to dehaze it (with the renders the fusion needs after the last fit).
    pub dehaze_s: f64,
    /// Seconds of the fit after it.
    pub fit_s: f64,
    /// Dehazed PSNR against its clear frame, and the input's.
    pub dehazed_db: f64,
    /// The input's PSNR against its clear frame.
    pub input_db: f64,
    /// The dark channel prior's PSNR against its clear frame (the single-image baseline).
    pub dcp_db: f64,
    /// The fit's last batch loss.
    pub loss: f64,
    /// At a checkpoint: PSNR of the frame dehazed by a fit from scratch on the ring's frames
    /// for `first_steps`, and its seconds.
    pub scratch: Option<(f64, f64)>,
}

fn clip(c: &StreamConfig) -> Result<Scene> {
    let fog = fog_model(c.fog).ok_or_else(|| crate::Error::Config(format!("unknown fog {}", c.fog)))?;
    let mut s = generate(&SyntheticConfig {
        width: c.size.0,
        height: c.size.1,
        frames: c.frames,
        spacing: c.spacing,
        fog,
        color_space: c.color_space,
        test_every: 0,
        seed: c.seed,
        ..Default::default()
    });
    s.frames.iter_mut().for_each(|f| f.split = Split::Train);
    c.depth.apply(&mut s, c.seed);
    add_sensor_noise(&mut s, SENSOR_NOISE, c.seed);
    Ok(s)
}

/// Frame `index` of `s` dehazed: its PSNR against its clear frame, and the input's.
fn dehazed(s: &mut Session, index: usize) -> Result<(f64, f64)> {
    let f = s.frame(index).expect("frame in range").clone();
    let mut out = f.image.clone();
    s.dehaze(index, &mut |i, c| out.data[3 * i..3 * i + 3].copy_from_slice(&c))?;
    let clear = f.clear.as_ref().expect("generated frames have their clear frame");
    Ok((psnr(&out, clear), psnr(&f.image, clear)))
}

/// The dark channel prior's PSNR on `frame` against its clear frame (the single-image baseline).
fn dcp_db(frame: &crate::data::Frame) -> f64 {
    let clear = frame.clear.as_ref().expect("generated frames have their clear frame");
    psnr(&crate::dehaze::dehaze(&frame.image).image, clear)
}

/// Streams the clip; `progress` hears of every frame.
pub fn run(ctx: &Arc<Context>, base: &FitConfig, c: &StreamConfig, progress: &mut dyn FnMut(&Row)) -> Result<Vec<Row>> {
    let scene = clip(c)?;
    let ring = c.ring as usize;
    let cap = Capacity::frames_of(c.ring, c.size.0, c.size.1);
    let mut s = Session::create(ctx, cap, base, Medium::Auto, BudgetPolicy::Shrink)?;
    s.set_ring(true);
    for f in &scene.frames[..ring] {
        s.add_frame(f.clone())?;
    }
    s.fit(Some(c.first_steps), 0.0, &mut |_| Control::Continue)?;
    let mut rows = Vec::new();
    for (k, f) in scene.frames.iter().enumerate().skip(ring) {
        let t = Instant::now();
        s.add_frame(f.clone())?;
        let add_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (dehazed_db, input_db) = dehazed(&mut s, ring - 1)?;
        let dehaze_s = t.elapsed().as_secs_f64();
        let dcp_db = dcp_db(f);
        let t = Instant::now();
        let end = s.fit(Some(c.steps_per_frame), 0.0, &mut |_| Control::Continue)?;
        let fit_s = t.elapsed().as_secs_f64();
        let checkpoint = c.checkpoint_every > 0 && (k + 1 - ring) % c.checkpoint_every as usize == 0;
        let scratch = if checkpoint {
            let t = Instant::now();
            let frames: Vec<_> = (0..ring).filter_map(|i| s.frame(i).cloned()).collect();
            let fresh = Scene { frames, ..scene.clone() };
            let mut r = Session::from_scene(ctx, fresh, base, Medium::Auto, BudgetPolicy::Shrink)?;
            r.fit(Some(c.first_steps), 0.0, &mut |_| Control::Continue)?;
            let (db, _) = dehazed(&mut r, ring - 1)?;
            Some((db, t.elapsed().as_secs_f64()))
        } else {
            None
        };
        let row =
            Row { frame: k as u32, add_s, dehaze_s, fit_s, dehazed_db, input_db, dcp_db, loss: end.last.loss, scratch };
        progress(&row);
        rows.push(row);
    }
    Ok(rows)
}

fn median(v: impl Iterator<Item = f64>) -> f64 {
    crate::stats::median(&mut v.collect::<Vec<f64>>()).unwrap_or(f64::NAN)
}

/// The stream's summary and its error over time (every checkpoint, and medians of the frames
/// between) as markdown; `surface_max_age` is the fit's.
pub fn markdown(c: &StreamConfig, surface_max_age: u32, rows: &[Row]) -> String {
    let per = |f: fn(&Row) -> f64| median(rows.iter().map(f));
    let space = if c.color_space == ColorSpace::Display { ", fog mixed in display space" } else { "" };
    let mut s = format!(
        "{} frames of {}x{} at {} m spacing, {} fog, {} depth{space}, seed {}; ring of {}, first fit {} steps, {} steps per new frame, \
         surfaces re-rendered when older than {} steps.\n\n\
         Seconds per frame (medians): add {:.3}, dehaze {:.2}, fit {:.2}, total {:.2}. \
         Dehazed {:.2} dB, input {:.2} dB, dark channel prior {:.2} dB (medians); \
         frames dehazed better than their input: {} of {}, than the dark channel prior: {} of {}.\n\n",
        rows.len() + c.ring as usize,
        c.size.0,
        c.size.1,
        c.spacing,
        c.fog,
        c.depth.name(),
        c.seed,
        c.ring,
        c.first_steps,
        c.steps_per_frame,
        surface_max_age,
        per(|r| r.add_s),
        per(|r| r.dehaze_s),
        per(|r| r.fit_s),
        per(|r| r.add_s + r.dehaze_s + r.fit_s),
        per(|r| r.dehazed_db),
        per(|r| r.input_db),
        per(|r| r.dcp_db),
        rows.iter().filter(|r| r.dehazed_db > r.input_db).count(),
        rows.len(),
        rows.iter().filter(|r| r.dehazed_db > r.dcp_db).count(),
        rows.len(),
    );
    s.push_str(
        "| frames | dehazed dB | input dB | DCP dB | s / frame | from scratch at the last: dehazed dB | its s |\n\
         |---|---:|---:|---:|---:|---:|---:|\n",
    );
    // Rows of the checkpoints' spacing, or of 30 frames without checkpoints.
    let every = if c.checkpoint_every > 0 { c.checkpoint_every } else { 30 } as usize;
    for chunk in rows.chunks(every) {
        let (first, last) = (chunk[0].frame, chunk[chunk.len() - 1].frame);
        let (scratch, scratch_s) = match chunk[chunk.len() - 1].scratch {
            Some((db, t)) => (format!("{db:.2}"), format!("{t:.1}")),
            None => ("-".into(), "-".into()),
        };
        s.push_str(&format!(
            "| {first}-{last} | {:.2} | {:.2} | {:.2} | {:.2} | {scratch} | {scratch_s} |\n",
            median(chunk.iter().map(|r| r.dehazed_db)),
            median(chunk.iter().map(|r| r.input_db)),
            median(chunk.iter().map(|r| r.dcp_db)),
            median(chunk.iter().map(|r| r.add_s + r.dehaze_s + r.fit_s)),
        ));
    }
    s.push_str("\n(medians over the frames of each row)\n");
    s
}
