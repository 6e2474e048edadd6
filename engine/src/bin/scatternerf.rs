//! The `scatternerf` command line: `demo`, `fit`, `generate`. Run `scatternerf help`.

use scatternerf::data::color::ColorSpace;
use scatternerf::data::files::OutputFolder;
use scatternerf::data::image_io::{save_gray16, save_rgb8};
use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::transforms;
use scatternerf::fit::{BudgetPolicy, Control, FitConfig, Medium, Progress, SavedCamera, SavedScene, Session, Target};
use scatternerf::gpu::{Context, ContextOptions, DeviceSelector};
use scatternerf::model::MediumKind;
use scatternerf::report::{depth_u16, write_outputs, InputResolution, Report};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

const USAGE: &str = "scatternerf: fit a foggy multi-view clip, render it dehazed, report the fog

usage:
  scatternerf demo [--out DIR] [--medium auto|none|homogeneous|field] [--steps N] [--time S] [--seed S] [--device D]
      generate the built-in foggy street (DIR/scene), fit it, write outputs and the report
      to DIR (default out/demo) and print the table of what it reached
  scatternerf fit SCENE_DIR --out DIR [--medium auto|none|homogeneous|field] [--steps N] [--time S]
                  [--memory-budget MiB] [--color-space auto|linear|display] [--seed S] [--device D]
                  [--max-pixels N]
      fit a scene in the instant-ngp / nerfstudio transforms.json layout; --config FILE.json
      sets any FitConfig field (capacity, rays, samples, losses, optimiser; see report.json)
      writes DIR/scene.snf too (the fitted scene, for render); captures of more than
      --max-pixels pixels in all (default 1048576) are fitted at the smallest integer
      downscale that fits, and every output comes back at the input resolution;
      --color-space auto (the default) decides from the data which space the fog was mixed in
  scatternerf render FITTED.snf --out DIR [--frame N] [--pose M00,...,M33]
                  [--intrinsics FX,FY,CX,CY,W,H] [--fog-scale K] [--memory-budget MiB] [--device D]
      render fitted frames (all by default) or a new camera-to-world pose (row-major, OpenGL
      convention) at fog scale K (0: dehazed, 1: as fitted, 2: twice as dense)
  scatternerf generate DIR [--fog none|homogeneous|height] [--sigma X] [--height-scale M]
                  [--frames N] [--width W] [--height H] [--seed S] [--color-space linear|display]
      write the built-in synthetic scene (frames, clear frames, depth, transforms.json)

--device takes an index or part of a device name (also SNF_DEVICE).";

/// Pixels fitted at most unless `--max-pixels` says otherwise (the C ABI's default too).
const MAX_PIXELS: u64 = scatternerf::fit::MAX_FITTED_PIXELS;

struct Args {
    positional: Vec<String>,
    flags: Vec<(String, String)>,
}

/// Splits `--name VALUE` options from positional arguments. Single-dash options, an option
/// given twice and an empty value are errors: a typo must not be ignored.
fn parse(argv: &[String]) -> Result<Args, String> {
    let mut a = Args { positional: Vec::new(), flags: Vec::new() };
    let mut it = argv.iter();
    while let Some(x) = it.next() {
        if let Some(name) = x.strip_prefix("--") {
            let v = it.next().ok_or_else(|| format!("--{name} needs a value"))?;
            if a.flags.iter().any(|(k, _)| k == name) {
                return Err(format!("--{name} is given twice"));
            }
            if v.is_empty() {
                return Err(format!("--{name} needs a value, got an empty one"));
            }
            a.flags.push((name.to_string(), v.clone()));
        } else if x.starts_with('-') && x.len() > 1 && x.parse::<f64>().is_err() {
            return Err(format!("unknown option {x}: options are written --name VALUE (see scatternerf help)"));
        } else {
            a.positional.push(x.clone());
        }
    }
    Ok(a)
}

impl Args {
    fn take(&mut self, name: &str) -> Option<String> {
        let i = self.flags.iter().position(|(k, _)| k == name)?;
        Some(self.flags.remove(i).1)
    }
    fn num<T: std::str::FromStr>(&mut self, name: &str) -> Result<Option<T>, String> {
        match self.take(name) {
            None => Ok(None),
            Some(v) => v.parse().map(Some).map_err(|_| format!("--{name}: {v:?} is not a valid number")),
        }
    }
    /// A number that must lie in `range`.
    fn ranged<T>(&mut self, name: &str, range: std::ops::RangeInclusive<T>) -> Result<Option<T>, String>
    where
        T: std::str::FromStr + PartialOrd + std::fmt::Display,
    {
        match self.num::<T>(name)? {
            Some(v) if !range.contains(&v) => {
                Err(format!("--{name} {v} is out of range: expected {}..={}", range.start(), range.end()))
            }
            v => Ok(v),
        }
    }
    /// The one positional argument a command takes.
    fn only_positional(&self, what: &str) -> Result<String, String> {
        match self.positional.as_slice() {
            [one] => Ok(one.clone()),
            [] => Err(format!("needs {what}")),
            [_, extra @ ..] => Err(format!("unexpected argument {:?} after {what}", extra[0])),
        }
    }
    fn finish(&self) -> Result<(), String> {
        match self.flags.first() {
            Some((k, _)) => Err(format!("unknown option --{k} (see scatternerf help)")),
            None => Ok(()),
        }
    }
}

/// The largest `--memory-budget` in MiB (1 TiB).
const MAX_BUDGET_MIB: u64 = 1 << 20;

fn color_space(v: Option<String>) -> Result<ColorSpace, String> {
    match v.as_deref() {
        None | Some("linear") => Ok(ColorSpace::Linear),
        Some("display") => Ok(ColorSpace::Display),
        Some(o) => Err(format!("--color-space {o:?}: expected linear or display")),
    }
}

fn context(device: Option<String>) -> Result<std::sync::Arc<Context>, String> {
    let device = device.map(|d| DeviceSelector::parse(&d)).unwrap_or_default();
    Context::new(&ContextOptions { device, ..Default::default() }).map_err(|e| e.to_string())
}

/// SIGINT / SIGTERM received so far. The first asks the fit to stop at its next submit and
/// write what it has; the second ends the process at once.
static SIGNALS: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    if SIGNALS.fetch_add(1, Ordering::SeqCst) >= 1 {
        // SAFETY: signal() and raise() are async-signal-safe; the default action ends the process.
        unsafe {
            libc::signal(sig, libc::SIG_DFL);
            libc::raise(sig);
        }
    }
}

/// Routes Ctrl-C and SIGTERM into the fit's own cancellation.
fn install_signal_handlers() {
    let handler: extern "C" fn(libc::c_int) = on_signal;
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: installs a handler that only touches an atomic (and, the second time, resets
        // the disposition and re-raises), which is async-signal-safe.
        unsafe { libc::signal(sig, handler as libc::sighandler_t) };
    }
}

fn interrupted() -> bool {
    SIGNALS.load(Ordering::SeqCst) > 0
}

fn progress_bar(p: &Progress) -> Control {
    let width = 30;
    let done = ((p.step as usize * width) / p.steps.max(1) as usize).min(width);
    eprint!(
        "\r[{}{}] step {:>5}/{} loss {:.5} psnr {:>5.2} dB {:>6.1} s{}",
        "#".repeat(done),
        ".".repeat(width - done),
        p.step,
        p.steps,
        p.loss,
        p.psnr,
        p.seconds,
        if p.skipped > 0 { format!(" ({} skipped)", p.skipped) } else { String::new() }
    );
    let _ = std::io::stderr().flush();
    if interrupted() {
        Control::Cancel
    } else {
        Control::Continue
    }
}

/// What a fit command ended with.
struct FitRun {
    report: Report,
    /// Stopped early by SIGINT / SIGTERM (the outputs are of the steps done).
    interrupted: bool,
}

fn run_fit(
    scene_dir: &Path,
    out: &Path,
    config: &FitConfig,
    device: Option<String>,
    auto: Auto,
    max_pixels: u64,
) -> Result<FitRun, String> {
    let scene = transforms::load(scene_dir).map_err(|e| e.to_string())?;
    for w in &scene.warnings {
        eprintln!("warning: {w}");
    }
    // Checked before any work: a fit must not end in an output folder it cannot write.
    let folder = OutputFolder::prepare(out, &scene.inputs).map_err(|e| e.to_string())?;
    // Frames live on the GPU at the resolution fitted: shrink large captures by the smallest
    // integer factor that brings them to max_pixels (and within a storage-buffer binding); the
    // outputs come back at the input resolution.
    let factor = scatternerf::fit::fitted_downscale(scene.pixel_count(), max_pixels);
    let (scene, input) = if factor > 1 {
        eprintln!(
            "{} pixels in all: fitting at 1/{factor} resolution ({} pixels); outputs at the input resolution",
            scene.pixel_count(),
            scene.pixel_count() / u64::from(factor * factor)
        );
        (scene.downscaled(factor), Some(scene))
    } else {
        (scene, None)
    };
    let mut config = *config;
    let color_space_reason = if auto.color_space {
        let d = scatternerf::fit::composite::decide(&scene);
        config.color_space = d.space;
        d.reason
    } else {
        format!("requested: {:?}", config.color_space)
    };
    eprintln!("compositing space {:?}: {color_space_reason}", config.color_space);
    let config = &config;
    let ctx = context(device)?;
    let medium = if auto.medium { Medium::Auto } else { Medium::Fixed(config.field.medium) };
    let mut session =
        Session::from_scene(&ctx, scene, config, medium, BudgetPolicy::Shrink).map_err(|e| e.to_string())?;
    eprintln!("capacity {}", session.capacity_reason());
    let (frames, test) = (session.scene().frames.len(), session.scene().split(scatternerf::data::Split::Test).count());
    eprintln!(
        "scene {}: {frames} frames ({test} test), device memory plan:\n{}",
        scene_dir.display(),
        session.memory_plan()
    );
    // The medium is chosen inside the fit, and inside its time budget (for frames without
    // depth, after a warm-up fit whose progress is shown).
    install_signal_handlers();
    let end = session.fit(Some(config.steps), config.time_limit_s, &mut progress_bar);
    // The progress line ends here, whatever the fit returned.
    eprintln!();
    eprintln!("{}", session.medium_reason());
    let outcome = end.and_then(|e| session.outcome(e)).map_err(|e| e.to_string())?;
    let interrupted = outcome.cancelled && interrupted();
    if interrupted {
        eprintln!(
            "interrupted after {} steps: writing the outputs and scene.snf of what was fitted (again to abort)",
            outcome.steps
        );
    }
    eprintln!("rendering {frames} frames and writing {}", out.display());
    let staging = folder.staging();
    let input = input.as_ref().map(|scene| InputResolution { scene, factor });
    let report =
        write_outputs(&mut session, &outcome, staging, input, &color_space_reason).map_err(|e| e.to_string())?;
    let mut saved = session.save().map_err(|e| e.to_string())?;
    if let Some(inp) = input {
        // `scatternerf render` brings the saved cameras back to the size of the frames given.
        saved.header.input_downscale = factor;
        for (c, f) in saved.header.cameras.iter_mut().zip(&inp.scene.frames) {
            c.input = Some(f.intrinsics);
        }
    }
    saved.save(&staging.join("scene.snf")).map_err(|e| e.to_string())?;
    folder.commit().map_err(|e| e.to_string())?;
    let saved = out.join("scene.snf");
    eprintln!("saved the fitted scene to {} (scatternerf render {} --out DIR ...)", saved.display(), saved.display());
    Ok(FitRun { report, interrupted })
}

fn parse_floats(text: &str, n: usize, what: &str) -> Result<Vec<f64>, String> {
    let v: Vec<f64> = text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| format!("{what}: {s:?} is not a number")))
        .collect::<Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("{what}: expected {n} numbers, got {}", v.len()));
    }
    Ok(v)
}

fn render_cmd(a: &mut Args) -> Result<(), String> {
    let file = a.only_positional("a FITTED.snf file").map_err(|e| format!("render {e}"))?;
    let out = PathBuf::from(a.take("out").ok_or("render needs --out DIR")?);
    let budget = a.ranged::<u64>("memory-budget", 1..=MAX_BUDGET_MIB)?;
    let k: f32 = a.num("fog-scale")?.unwrap_or(1.0);
    if !(k.is_finite() && k >= 0.0) {
        return Err("--fog-scale must be >= 0".into());
    }
    let device = a.take("device");
    let frame: Option<usize> = a.num("frame")?;
    let pose = a.take("pose");
    let intr = a.take("intrinsics");
    a.finish()?;
    let mut saved = SavedScene::load(Path::new(&file)).map_err(|e| e.to_string())?;
    if let Some(mib) = budget {
        saved.header.config.memory_budget = mib << 20;
    }
    let mut seen = std::collections::HashSet::new();
    if let Some(c) = saved.header.cameras.iter().find(|c| !seen.insert(&c.stem)) {
        return Err(format!("{file}: two cameras are named {:?}; their outputs would overwrite each other", c.stem));
    }
    let mut extra = Vec::new();
    if let Some(p) = pose {
        let m = parse_floats(&p, 16, "--pose (camera-to-world, row-major, OpenGL convention)")?;
        let pose = [
            [m[0], m[1], m[2], m[3]],
            [m[4], m[5], m[6], m[7]],
            [m[8], m[9], m[10], m[11]],
            [m[12], m[13], m[14], m[15]],
        ];
        scatternerf::data::camera::check_pose(&pose).map_err(|e| format!("--pose: {e}"))?;
        let intrinsics = match intr {
            Some(t) => {
                let v = parse_floats(&t, 6, "--intrinsics (fx,fy,cx,cy,width,height)")?;
                let side = |x: f64, name: &str| -> Result<u32, String> {
                    let max = f64::from(scatternerf::data::camera::MAX_SIDE);
                    if !(x.fract() == 0.0 && (1.0..=max).contains(&x)) {
                        return Err(format!("--intrinsics: {name} {x} must be a whole number in 1..={max}"));
                    }
                    Ok(x as u32)
                };
                let c = scatternerf::data::camera::Intrinsics {
                    width: side(v[4], "width")?,
                    height: side(v[5], "height")?,
                    fx: v[0],
                    fy: v[1],
                    cx: v[2],
                    cy: v[3],
                    distortion: None,
                };
                scatternerf::data::camera::check_intrinsics(&c).map_err(|e| format!("--intrinsics: {e}"))?;
                c
            }
            None => {
                let first = saved.header.cameras.first().ok_or("the saved scene has no camera")?;
                first.input.unwrap_or(first.intrinsics)
            }
        };
        // At the size of the frames the fit was given: rendered shrunk as they were, then upsampled.
        let k = saved.header.input_downscale;
        let (fitted, input) = if k > 1 { (intrinsics.downscaled(k), Some(intrinsics)) } else { (intrinsics, None) };
        extra.push(SavedCamera { stem: "pose".into(), intrinsics: fitted, pose, input });
    } else if intr.is_some() {
        return Err("--intrinsics needs --pose".into());
    }
    let ctx = context(device)?;
    let mut session = Session::load(&ctx, &saved, &extra).map_err(|e| e.to_string())?;
    eprintln!(
        "{} cameras, render-only (no training buffers, no frame pixels): {:.2} MiB device memory",
        session.scene().frames.len(),
        session.memory_plan().total_bytes() as f64 / f64::from(1u32 << 20)
    );
    let count = session.scene().frames.len();
    let indices: Vec<usize> = match (frame, extra.is_empty()) {
        (Some(i), _) if i >= saved.header.cameras.len() => {
            return Err(format!("--frame {i}: the scene has {} frames", saved.header.cameras.len()))
        }
        (Some(i), true) => vec![i],
        (Some(i), false) => vec![i, count - 1],
        (None, false) => vec![count - 1],
        (None, true) => (0..saved.header.cameras.len()).collect(),
    };
    if out.exists() && !out.is_dir() {
        return Err(format!("--out {}: exists and is not a folder", out.display()));
    }
    std::fs::create_dir_all(&out).map_err(|e| format!("--out {}: {e}", out.display()))?;
    let err = |e: scatternerf::Error| e.to_string();
    for i in indices {
        // At the size of the frames the fit was given (upsampled when it saw them shrunk).
        let (up, _) = session.render_at_input(Target::Frame(i), k, false).map_err(err)?;
        let r = &up.render;
        let stem = &session.scene().frames[i].stem;
        let (w, h) = (r.foggy.width, r.foggy.height);
        save_rgb8(&out.join(format!("{stem}_foggy_k{k}.png")), &r.foggy).map_err(err)?;
        // No observation to see through here: the fitted clear scene, named as fit names it.
        save_rgb8(&out.join(format!("{stem}_clear_render.png")), &r.clear).map_err(err)?;
        let raw = depth_u16(&r.depth, saved.header.depth_unit_scale);
        save_gray16(&out.join(format!("{stem}_depth.png")), w, h, &raw).map_err(err)?;
        save_rgb8(&out.join(format!("{stem}_transmission.png")), &scatternerf::render::gray(&r.transmission, w, h))
            .map_err(err)?;
        println!("rendered {stem} (fog scale {k}) to {}", out.display());
    }
    Ok(())
}

fn print_table(r: &Report) {
    let e = &r.evaluation;
    let q = |q: &Option<scatternerf::report::Quality>| match q {
        Some(q) => format!("{:.2} dB / {:.3}", q.psnr, q.ssim),
        None => "n/a".into(),
    };
    println!("\n| {} frames ({}) | PSNR / SSIM |", e.frames.len(), if e.held_out { "held out" } else { "all" });
    println!("|---|---|");
    println!("| foggy re-render vs input | {} |", q(&e.foggy));
    if e.foggy_fitted.is_some() {
        println!("| the same at the resolution fitted | {} |", q(&e.foggy_fitted));
    }
    println!("| dehazed (fused from every frame that sees it) vs clear | {} |", q(&e.dehazed));
    println!("| dehazed per pixel (the frame alone through the fitted fog) vs clear | {} |", q(&e.dehazed_per_pixel));
    println!("| fitted clear scene rendered alone vs clear | {} |", q(&e.clear_render));
    println!("| dark channel prior vs clear | {} |", q(&e.dcp_baseline));
    println!("| dark channel prior, guided filter, in the compositing space, vs clear | {} |", q(&e.dcp_guided));
    println!("| foggy input vs clear | {} |", q(&e.foggy_input));
    if !e.near_far.is_empty() {
        let db = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.2} dB"));
        println!("\n| PSNR | near (with input depth) | far (without) |\n|---|---|---|");
        for n in &e.near_far {
            println!("| {} | {} | {} |", n.output, db(n.near), db(n.far));
        }
    }
    println!("dehazed: {}", e.dehazed_method);
    if let Some(c) = &r.fusion_noise {
        println!(
            "fusion noise measured on the frames: observation {:.4}, render {:.4} (compositing space; {} view pairs, {} pixels)",
            c.observation, c.render, c.pairs, c.pixels
        );
    }
    let f = &r.fog;
    println!(
        "\nfog: sigma_p {:.4} /unit (visibility {:.1}), airlight [{:.3}, {:.3}, {:.3}], medium {:?}",
        f.sigma_p, f.visibility, f.airlight[0], f.airlight[1], f.airlight[2], f.medium
    );
    if let Some(m) = &r.fog_measured {
        println!(
            "fog measured on the views: sigma_p {:.4} /unit +- {:.1}% (visibility {:.1}){}, airlight [{:.3}, {:.3}, {:.3}]",
            m.sigma_p,
            100.0 * m.rel_std,
            m.visibility,
            if m.height_fog { ", a height fog (at the scene centre)" } else { "" },
            m.airlight[0],
            m.airlight[1],
            m.airlight[2]
        );
    }
    if let (Some(s), Some(a)) = (e.sigma_p_error, e.airlight_error) {
        let sigma =
            e.sigma_p_error_measured.map_or(String::new(), |m| format!(" (measured on the views {:.1}%)", 100.0 * m));
        let air = e.airlight_error_measured.map_or(String::new(), |m| format!(" (measured on the views {m:.4})"));
        println!("fog error vs ground truth: sigma_p {:.1}%{sigma}, airlight {a:.4}{air}", 100.0 * s);
    }
    if let Some(d) = e.depth_mae {
        println!("depth MAE {d:.3} units");
    }
    println!(
        "fit: {} steps in {:.1} s ({} skipped; {} rays a step, {:.0} rays a second), {:.1} MiB device memory",
        r.fit.steps,
        r.fit.seconds,
        r.fit.skipped,
        r.config.rays_per_step,
        f64::from(r.fit.steps) * f64::from(r.config.rays_per_step) / r.fit.seconds.max(1e-9),
        r.memory_bytes as f64 / 1048576.0
    );
}

/// What the fit decides from the data itself: the medium model, the compositing space.
#[derive(Clone, Copy)]
struct Auto {
    medium: bool,
    color_space: bool,
}

/// The config, and what is to be decided from the data.
fn fit_config(a: &mut Args, mut c: FitConfig) -> Result<(FitConfig, Auto), String> {
    let from_file = a.flags.iter().any(|(k, _)| k == "config");
    if let Some(path) = a.take("config") {
        let text = std::fs::read_to_string(&path).map_err(|e| format!("--config {path}: {e}"))?;
        c = serde_json::from_str(&text).map_err(|e| format!("--config {path}: {e}"))?;
    }
    if let Some(s) = a.ranged::<u32>("steps", 1..=10_000_000)? {
        c.steps = s;
        // Without --time a short fit keeps the configured pace (600 steps by default):
        // decaying within 100 steps cost 0.7 dB of clear render and 0.9 m of depth MAE on the
        // street (two seeds); the field is under-trained at that budget. With --time the
        // schedule runs on the budget (FitConfig::lr_schedule), which ends with the steps.
        c.adam.decay_steps = c.adam.decay_steps.max(s);
    }
    if let Some(t) = a.ranged::<f64>("time", 0.0..=1e7)? {
        c.time_limit_s = t;
    }
    if let Some(s) = a.num::<u64>("seed")? {
        c.seed = s;
    }
    if let Some(m) = a.ranged::<u64>("memory-budget", 1..=MAX_BUDGET_MIB)? {
        c.memory_budget = m << 20;
    }
    if c.steps == 0 {
        return Err("steps must be >= 1 (an untrained scene is not a fit)".into());
    }
    // Unless given (or set by a --config file), decided from the data (fit::composite).
    let space_auto = match a.take("color-space").as_deref() {
        Some("auto") => true,
        None => !from_file,
        other => {
            c.color_space = color_space(other.map(str::to_string))?;
            false
        }
    };
    let auto = match a.take("medium").as_deref() {
        None | Some("auto") => true,
        Some("homogeneous") => {
            c.field.medium = MediumKind::Homogeneous;
            false
        }
        Some("none") => {
            c.field.medium = MediumKind::None;
            false
        }
        Some("field") => {
            c.field.medium = MediumKind::Field;
            false
        }
        Some(o) => return Err(format!("--medium {o:?}: expected auto, none, homogeneous or field")),
    };
    Ok((c, Auto { medium: auto, color_space: space_auto }))
}

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    // Ok(true): the fit was interrupted by a signal and wrote what it had.
    let result = (|| -> Result<bool, String> {
        let Some(cmd) = argv.first() else { return Err(USAGE.into()) };
        let mut a = parse(&argv[1..])?;
        match cmd.as_str() {
            "help" | "--help" | "-h" => {
                println!("{USAGE}");
                Ok(false)
            }
            "demo" => {
                let out = PathBuf::from(a.take("out").unwrap_or_else(|| "out/demo".into()));
                let device = a.take("device");
                // Sized for two minutes in all on a 2-core machine with lavapipe: the fit stops at
                // 100 s (260 steps on 2026-12-22) or 600 steps. Its dehazed output was better at
                // 100 s than at 150 s (390 steps, the same day: 24.11 / 0.937 against 23.14 /
                // 0.920; the foggy re-render 0.8 dB and the clear render 0.3 dB lower; README).
                let d = FitConfig::default();
                let adam = scatternerf::network::AdamConfig { decay_steps: 600, ..d.adam };
                let defaults = FitConfig { steps: 600, time_limit_s: 100.0, adam, ..d };
                let (config, auto) = fit_config(&mut a, defaults)?;
                a.finish()?;
                if let Some(x) = a.positional.first() {
                    return Err(format!("demo takes no argument, got {x:?}"));
                }
                let scene_dir = out.join("scene");
                let t = std::time::Instant::now();
                let sc = SyntheticConfig { seed: config.seed, ..Default::default() };
                synthetic::write(&sc, &scene_dir).map_err(|e| e.to_string())?;
                eprintln!(
                    "generated the built-in foggy street in {} ({:.1} s)",
                    scene_dir.display(),
                    t.elapsed().as_secs_f64()
                );
                let r = run_fit(&scene_dir, &out, &config, device, auto, MAX_PIXELS)?;
                print_table(&r.report);
                println!("total {:.1} s; outputs in {}", t.elapsed().as_secs_f64(), out.display());
                Ok(r.interrupted)
            }
            "fit" => {
                let scene = a.only_positional("a SCENE_DIR").map_err(|e| format!("fit {e}"))?;
                let out = a.take("out").ok_or("fit needs --out DIR")?;
                let device = a.take("device");
                let max_pixels = a.ranged::<u64>("max-pixels", 1..=u64::from(u32::MAX))?.unwrap_or(MAX_PIXELS);
                let (config, auto) = fit_config(&mut a, FitConfig::default())?;
                a.finish()?;
                let r = run_fit(Path::new(&scene), Path::new(&out), &config, device, auto, max_pixels)?;
                print_table(&r.report);
                Ok(r.interrupted)
            }
            "render" => render_cmd(&mut a).map(|_| false),
            "generate" => {
                let dir = a.only_positional("a DIR").map_err(|e| format!("generate {e}"))?;
                let mut c = SyntheticConfig::default();
                let sigma = a.num::<f64>("sigma")?.unwrap_or(0.04);
                let hs = a.num::<f64>("height-scale")?.unwrap_or(4.0);
                c.fog = match a.take("fog").as_deref() {
                    None | Some("homogeneous") => FogModel::Homogeneous { sigma_p: sigma },
                    Some("none") => FogModel::None,
                    Some("height") => FogModel::Height { sigma_p: sigma, height_scale: hs },
                    Some(o) => return Err(format!("--fog {o:?}: expected none, homogeneous or height")),
                };
                if !(sigma.is_finite() && (0.0..=10.0).contains(&sigma)) {
                    return Err(format!("--sigma {sigma} must be in 0..=10 (1/m)"));
                }
                if !(hs.is_finite() && hs > 0.0 && hs <= 1e4) {
                    return Err(format!("--height-scale {hs} must be in (0, 1e4] m"));
                }
                let max = scatternerf::data::camera::MAX_SIDE;
                c.frames = a.ranged("frames", 1..=10_000)?.unwrap_or(c.frames);
                c.width = a.ranged("width", 1..=max)?.unwrap_or(c.width);
                c.height = a.ranged("height", 1..=max)?.unwrap_or(c.height);
                c.seed = a.num("seed")?.unwrap_or(c.seed);
                c.color_space = color_space(a.take("color-space"))?;
                let budget = a.ranged::<u64>("memory-budget", 1..=MAX_BUDGET_MIB)?.unwrap_or(512) << 20;
                a.finish()?;
                scatternerf::data::camera::check_size(u64::from(c.width), u64::from(c.height))
                    .map_err(|e| format!("--width/--height: {e}"))?;
                // Foggy and clear frames (f32 RGB) and depth are held in memory while written.
                let bytes = u64::from(c.frames) * u64::from(c.width) * u64::from(c.height) * 28;
                if bytes > budget {
                    return Err(format!(
                        "{} frames of {}x{} need {} MiB of memory, over the budget of {} MiB (--memory-budget)",
                        c.frames,
                        c.width,
                        c.height,
                        bytes >> 20,
                        budget >> 20
                    ));
                }
                let s = synthetic::write(&c, Path::new(&dir)).map_err(|e| e.to_string())?;
                println!("wrote {} frames to {dir}", s.frames.len());
                Ok(false)
            }
            other => Err(format!("unknown command {other:?}\n\n{USAGE}")),
        }
    })();
    match result {
        Ok(false) => {}
        Ok(true) => std::process::exit(130),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
