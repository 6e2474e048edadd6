//! The benchmark suite (not a test). Modes:
//! - `micro` (default): measured FP32 peak, copy bandwidth, dispatch and submit overhead, and
//!   both MLP paths' forward and backward throughput in GFLOP/s and as a fraction of the
//!   measured peak, plus a full training step. Every figure is a median over R timed runs after
//!   a warm-up run, from GPU timestamps where the device has them; every MLP figure is printed
//!   with its maximum error against the f64 reference on a sample of rows, measured in the same
//!   run.
//! - `fits`: speed against error: the built-in scenes fitted under several configurations for
//!   a wall-clock budget, evaluated at regular intervals; writes `fits.csv`, `fits.md` and PNG
//!   plots of error against time; `--scenes NAME,...` runs only those scenes.
//! - `ablation`: the paper's Tab. 3 in our terms, each row with its time (`ablation.md`).
//! - `scaling`: ms per step and memory as frames, resolution and fog density grow (`scaling.md`).
//! - `dehaze`: dehazing where it is hard: fog densities, ground fog, display-space fog and
//!   depth conditions (exact, stereo-like, none), `--seeds N` seeds each, every output (input,
//!   DCP, per pixel, fused, clear render, single-frame oracle) on all, near and far pixels
//!   (`dehaze.md`); `--cells FOG:DEPTH[:SPACE[:FIT]],...` picks cells (SPACE: the
//!   fog's compositing space, FIT: the one the fit assumes; linear or display).
//! - `stream`: a stream of frames through a ring in fixed memory, each dehazed as it arrives
//!   and followed by a short fit; seconds per frame and the dehazed error over time against a
//!   fit from scratch (`stream.md`); `--frames N --ring R --steps K` shape it.
//! - `render`: render speed at equal error: a 12-frame 160x96 street fitted for S/6, S/2.4 and
//!   S seconds, every frame rendered with empty-space skipping and with every sample evaluated,
//!   seconds per frame, samples evaluated, how far apart the renders are, seconds per fused
//!   dehazed frame (`render.md`), `--seeds N` seeds.
//! - `capture`: a capture as its tool published it (`--scene DIR`, transforms.json), fitted at
//!   the command line's downscale (`--max-pixels`) under the named configurations
//!   (`--configs`, default `auto`) for S seconds, its held-out foggy re-render against time
//!   (`capture.md`, `capture.csv`); not part of `all`.
//! - `all`: the seven above `capture` in turn.
//!
//! `cargo run --release --bin bench -- [MODE] [--rows N --repeats R --csv PATH] [--seconds S
//! --every S --out DIR]`; pick the device with `SNF_DEVICE`.

use scatternerf::gpu::{Arena, BoundKernel, BufferKind, Context, ContextOptions, MemoryPlan, Program};
use scatternerf::kernels::mlp_weight_grad::GradReduce;
use scatternerf::kernels::{self, empty, fp32_peak, hash_encode as he, hash_encode_backward as heb, PushConstants};
use scatternerf::model::field_layout::FieldConfig;
use scatternerf::model::{Activation, MlpShape};
use scatternerf::network::{AdamConfig, MlpPath, PathChoice};
use scatternerf::reference;
use scatternerf::testing::{Lcg, MlpFixture, Scratch};
use std::io::Write;
use std::sync::Arc;
use std::time::Instant;

struct Args {
    mode: String,
    rows: u32,
    repeats: usize,
    csv: Option<String>,
    seconds: f64,
    every: f64,
    out: std::path::PathBuf,
    seeds: u64,
    first_seed: u64,
    cells: Option<String>,
    frames: u32,
    ring: u32,
    steps: u32,
    max_age: Option<u32>,
    checkpoint: u32,
    scene: Option<std::path::PathBuf>,
    configs: String,
    scenes: Option<String>,
    max_pixels: u64,
    config: Option<std::path::PathBuf>,
}

impl Args {
    /// The fit configuration of dehaze and stream: the defaults, or `--config`'s file (any
    /// FitConfig fields; the rest default), for ablations of one setting.
    fn fit_config(&self) -> scatternerf::Result<scatternerf::fit::FitConfig> {
        let Some(path) = &self.config else { return Ok(scatternerf::fit::FitConfig::default()) };
        let text = std::fs::read_to_string(path)
            .map_err(|e| scatternerf::Error::Config(format!("--config {}: {e}", path.display())))?;
        serde_json::from_str(&text).map_err(|e| scatternerf::Error::Config(format!("--config {}: {e}", path.display())))
    }
}

const USAGE: &str = "usage: bench [micro|fits|ablation|scaling|dehaze|stream|render|capture|all]
  micro:    [--rows N (65536)] [--repeats R (5)] [--csv PATH]
  fits, ablation, scaling: [--seconds S (60): fit budget] [--every S (10): evaluation interval]
            [--out DIR (out/bench)]; fits: [--scenes NAME,... (all)]: homogeneous (every
            configuration), light, dense, extreme (auto and cleared), height, clear
  dehaze:   [--seconds S] [--seeds N (2)] [--first-seed K (1): seeds K..K+N-1] [--cells FOG:DEPTH[:SPACE[:FIT]],... (all)]
            FOG: clear, thin, light, moderate, dense, ground; DEPTH: exact, stereo, none; SPACE (the fog's
            compositing) and FIT (the fit's): linear (default) or display; [--config FILE.json]:
            FitConfig fields to fit with instead of the defaults (dehaze and stream)
  stream:   [--frames N (300)] [--ring R (20)] [--steps K (10): steps per new frame] [--seeds N]
            [--cells FOG:DEPTH[:SPACE[:FIT]],... (moderate:exact)] [--max-age STEPS (the default
            surface_max_age)] [--checkpoint N (30): a fit from scratch every N frames, 0 none]
  render:   [--seconds S (60): the last fit budget] [--seeds N]
  capture:  --scene DIR [--seconds S] [--every S] [--configs NAME,... (auto)] [--max-pixels N
            (1048576)]: a transforms.json capture's held-out re-render against time; NAME one
            of auto, none, homogeneous, field, small, large, narrow, coarse, display, cleared,
            step-lr, or file: --config FILE.json's settings (auto medium)";

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        mode: "micro".into(),
        rows: 65536,
        repeats: 5,
        csv: None,
        seconds: 60.0,
        every: 10.0,
        out: "out/bench".into(),
        seeds: 2,
        first_seed: 1,
        cells: None,
        frames: 300,
        ring: 20,
        steps: 10,
        max_age: None,
        checkpoint: 30,
        scene: None,
        configs: "auto".into(),
        scenes: None,
        max_pixels: scatternerf::fit::MAX_FITTED_PIXELS,
        config: None,
    };
    let mut it = std::env::args().skip(1).peekable();
    if let Some(m) = it.next_if(|m| !m.starts_with('-')) {
        a.mode = m;
    }
    while let Some(k) = it.next() {
        let mut val = || it.next().ok_or_else(|| format!("{k} needs a value"));
        match k.as_str() {
            "--rows" => a.rows = val()?.parse().map_err(|e| format!("--rows: {e}"))?,
            "--repeats" => a.repeats = val()?.parse().map_err(|e| format!("--repeats: {e}"))?,
            "--csv" => a.csv = Some(val()?),
            "--seconds" => a.seconds = val()?.parse().map_err(|e| format!("--seconds: {e}"))?,
            "--every" => a.every = val()?.parse().map_err(|e| format!("--every: {e}"))?,
            "--out" => a.out = val()?.into(),
            "--seeds" => a.seeds = val()?.parse().map_err(|e| format!("--seeds: {e}"))?,
            "--first-seed" => a.first_seed = val()?.parse().map_err(|e| format!("--first-seed: {e}"))?,
            "--cells" => a.cells = Some(val()?),
            "--frames" => a.frames = val()?.parse().map_err(|e| format!("--frames: {e}"))?,
            "--ring" => a.ring = val()?.parse().map_err(|e| format!("--ring: {e}"))?,
            "--steps" => a.steps = val()?.parse().map_err(|e| format!("--steps: {e}"))?,
            "--max-age" => a.max_age = Some(val()?.parse().map_err(|e| format!("--max-age: {e}"))?),
            "--checkpoint" => a.checkpoint = val()?.parse().map_err(|e| format!("--checkpoint: {e}"))?,
            "--scene" => a.scene = Some(val()?.into()),
            "--configs" => a.configs = val()?,
            "--scenes" => a.scenes = Some(val()?),
            "--max-pixels" => a.max_pixels = val()?.parse().map_err(|e| format!("--max-pixels: {e}"))?,
            "--config" => a.config = Some(val()?.into()),
            "-h" | "--help" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            other => return Err(format!("unknown argument {other}\n{USAGE}")),
        }
    }
    if a.rows == 0 || a.repeats == 0 {
        return Err("--rows and --repeats must be > 0".into());
    }
    if !(a.seconds > 0.0 && a.every > 0.0) {
        return Err("--seconds and --every must be > 0".into());
    }
    if !["micro", "fits", "ablation", "scaling", "dehaze", "stream", "render", "capture", "all"]
        .contains(&a.mode.as_str())
    {
        return Err(format!("unknown mode {}\n{USAGE}", a.mode));
    }
    if a.mode == "capture" && a.scene.is_none() {
        return Err(format!("capture needs --scene DIR\n{USAGE}"));
    }
    Ok(a)
}

/// Median milliseconds of `prog` after one warm-up run: GPU time from timestamps (when the
/// program has them and `wall` is false), else wall-clock time including the submit.
fn median_ms(prog: &mut Program, repeats: usize, wall: bool) -> scatternerf::Result<f64> {
    prog.run()?;
    let mut t = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let start = Instant::now();
        prog.run()?;
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        t.push(if wall { elapsed } else { prog.gpu_ms().unwrap_or(elapsed) });
    }
    Ok(scatternerf::stats::median(&mut t).unwrap_or(f64::NAN))
}

fn time_ms(prog: &mut Program, repeats: usize) -> scatternerf::Result<f64> {
    median_ms(prog, repeats, false)
}

fn wall_ms(prog: &mut Program, repeats: usize) -> scatternerf::Result<f64> {
    median_ms(prog, repeats, true)
}

struct Row {
    what: String,
    value: f64,
    unit: &'static str,
    note: String,
}

fn main() {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let result = Context::new(&ContextOptions::default()).and_then(|ctx| {
        let m = args.mode.as_str();
        if m == "micro" || m == "all" {
            run(&ctx, &args)?;
        }
        if m == "fits" || m == "all" {
            suite::fits(&ctx, &args)?;
        }
        if m == "ablation" || m == "all" {
            suite::ablation(&ctx, &args)?;
        }
        if m == "scaling" || m == "all" {
            suite::scaling(&ctx, &args)?;
        }
        if m == "dehaze" || m == "all" {
            suite::dehaze(&ctx, &args)?;
        }
        if m == "stream" || m == "all" {
            suite::stream(&ctx, &args)?;
        }
        if m == "render" || m == "all" {
            suite::render(&ctx, &args)?;
        }
        if m == "capture" {
            suite::capture(&ctx, &args)?;
        }
        Ok(())
    });
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// The fit-level benchmarks: run, print, write files.
mod suite {
    use super::Args;
    use scatternerf::bench::{self, curves, dehaze};
    use scatternerf::data::color::ColorSpace;
    use scatternerf::data::synthetic::DepthCondition;
    use scatternerf::gpu::Context;
    use scatternerf::{Error, Result};
    use std::sync::Arc;

    fn write(args: &Args, name: &str, text: &str) -> Result<()> {
        std::fs::create_dir_all(&args.out).map_err(|e| Error::Config(format!("{}: {e}", args.out.display())))?;
        let p = args.out.join(name);
        std::fs::write(&p, text).map_err(|e| Error::Config(format!("{}: {e}", p.display())))?;
        println!("wrote {}", p.display());
        Ok(())
    }

    fn header(ctx: &Context, what: &str, args: &Args) {
        println!(
            "\n# {what}\ndevice: {}\nfit budget {} s, evaluated every {} s\n",
            ctx.describe(),
            args.seconds,
            args.every
        );
    }

    pub fn fits(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        header(ctx, "speed against error", args);
        let main = bench::scene("homogeneous", 1).expect("built-in scene");
        let mut runs: Vec<(String, scatternerf::data::Scene, curves::Named)> = Vec::new();
        for named in curves::configurations() {
            runs.push(("homogeneous".into(), main.clone(), named));
        }
        let auto = curves::configurations()[0];
        for name in ["light", "dense", "extreme", "height", "clear"] {
            runs.push((name.into(), bench::scene(name, 1).expect("built-in scene"), auto));
        }
        // Cleared sampling where fog takes the most of a ray: extreme fog.
        let cleared = *curves::configurations().iter().find(|n| n.name == "cleared").expect("configuration");
        runs.push(("extreme".into(), bench::scene("extreme", 1).expect("built-in scene"), cleared));
        if let Some(only) = &args.scenes {
            let names: Vec<&str> = only.split(',').collect();
            if let Some(bad) = names.iter().find(|n| !bench::SCENES.contains(n)) {
                return Err(Error::Config(format!("--scenes: unknown scene {bad:?} (one of {:?})", bench::SCENES)));
            }
            runs.retain(|r| names.contains(&r.0.as_str()));
        }
        let mut all = Vec::new();
        for (scene_name, scene, named) in &runs {
            let c = curves::fit_curve(ctx, scene, scene_name, named, args.seconds, args.every, &mut |p| {
                let q = p.eval.dehazed.map_or("n/a".into(), |q| format!("{:.2} dB / {:.3}", q.psnr, q.ssim));
                println!(
                    "  {scene_name:>11} {:>11}  {:6.1} s  step {:5}  {:7.0} rays/s  dehazed {q}",
                    named.name, p.seconds, p.steps, p.rays_per_s
                );
            })?;
            all.push(c);
        }
        let same_scene: Vec<_> = all.iter().filter(|c| c.scene == "homogeneous").cloned().collect();
        let scenes: Vec<_> = all.iter().filter(|c| c.config == "auto").cloned().collect();
        let others: Vec<_> = all.iter().filter(|c| c.scene != "homogeneous").cloned().collect();
        let large = same_scene.iter().find(|c| c.config == "large");
        let md = format!(
            "{}\n{}",
            curves::markdown(&same_scene, large),
            curves::markdown(&others, None).lines().skip(2).collect::<Vec<_>>().join("\n")
        );
        println!("\n{md}");
        write(args, "fits.md", &md)?;
        write(args, "fits.csv", &curves::csv(&all))?;
        let dehazed_psnr: fn(&curves::Point) -> Option<f64> = |p| p.eval.dehazed.map(|q| q.psnr);
        let dehazed_ssim: fn(&curves::Point) -> Option<f64> = |p| p.eval.dehazed.map(|q| q.ssim);
        for (curves_, file, what) in [
            (&same_scene, "fits_configs", "homogeneous fog 0.04: configurations"),
            (&scenes, "fits_scenes", "auto on each scene"),
        ] {
            for (metric, m, label) in
                [(dehazed_psnr, "psnr", "dehazed psnr db"), (dehazed_ssim, "ssim", "dehazed ssim")]
            {
                let img = curves::plot(curves_, what, label, metric).render(760, 420);
                let p = args.out.join(format!("{file}_{m}.png"));
                scatternerf::data::image_io::save_rgb8(&p, &img)?;
                println!("wrote {}", p.display());
            }
        }
        Ok(())
    }

    pub fn capture(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        let dir = args.scene.as_deref().expect("checked by parse_args");
        header(ctx, &format!("a capture as published: {}", dir.display()), args);
        let scene = scatternerf::data::transforms::load(dir)?;
        for w in &scene.warnings {
            println!("warning: {w}");
        }
        let factor = scatternerf::fit::fitted_downscale(scene.pixel_count(), args.max_pixels);
        let scene = scene.downscaled(factor);
        let (w, h) = scene.frames.first().map_or((0, 0), |f| (f.image.width, f.image.height));
        println!(
            "{} frames ({} held out), fitted at 1/{factor} ({w}x{h})",
            scene.frames.len(),
            scene.split(scatternerf::data::Split::Test).count()
        );
        let mut known = curves::configurations();
        if args.config.is_some() {
            known.push(curves::Named { name: "file", config: args.fit_config()?, auto: true });
        }
        let mut all = Vec::new();
        for name in args.configs.split(',') {
            let named = known.iter().find(|n| n.name == name).ok_or_else(|| {
                Error::Config(format!("--configs: unknown configuration {name:?} (\"file\" needs --config)"))
            })?;
            let c = curves::fit_curve(ctx, &scene, "capture", named, args.seconds, args.every, &mut |p| {
                let q = |q: Option<scatternerf::report::Quality>| {
                    q.map_or("n/a".into(), |q| format!("{:.2} dB / {:.3}", q.psnr, q.ssim))
                };
                println!(
                    "  {:>11}  {:6.1} s  step {:5}  {:7.0} rays/s  held-out re-render {}  dehazed {}",
                    named.name,
                    p.seconds,
                    p.steps,
                    p.rays_per_s,
                    q(p.eval.foggy),
                    q(p.eval.dehazed)
                );
            })?;
            all.push(c);
        }
        let md = curves::markdown(&all, None);
        println!("\n{md}");
        write(args, "capture.md", &md)?;
        write(args, "capture.csv", &curves::csv(&all))
    }

    pub fn ablation(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        header(ctx, "ablation (paper Tab. 3) on the homogeneous-fog street", args);
        let scene = bench::scene("homogeneous", 1).expect("built-in scene");
        let rows = bench::ablation::run(ctx, &scene, &scatternerf::fit::FitConfig::default(), args.seconds)?;
        let md = bench::ablation::markdown(&rows);
        println!("{md}");
        write(args, "ablation.md", &md)
    }

    /// The cells of `--cells` (`default` without it): FOG:DEPTH[:SPACE[:FIT]], SPACE the one
    /// the generator composites the fog in, FIT the one the fit assumes (each linear, the
    /// product's default, unless said).
    fn cells(args: &Args, default: &str) -> Result<Vec<(&'static str, DepthCondition, ColorSpace, ColorSpace)>> {
        let spec = args.cells.as_deref().unwrap_or(default);
        let space = |p: Option<&&str>| match p {
            None | Some(&"linear") => Some(ColorSpace::Linear),
            Some(&"display") => Some(ColorSpace::Display),
            Some(_) => None,
        };
        spec.split(',')
            .map(|c| {
                let parts: Vec<&str> = c.trim().split(':').collect();
                let fog = dehaze::FOGS.into_iter().find(|f| Some(f) == parts.first());
                let depth = DepthCondition::ALL.into_iter().find(|d| Some(&d.name()) == parts.get(1));
                match (fog, depth, space(parts.get(2)), space(parts.get(3)), parts.len() <= 4) {
                    (Some(f), Some(d), Some(s), Some(fit), true) => Ok((f, d, s, fit)),
                    _ => Err(Error::Config(format!(
                        "--cells: {c:?} is not FOG:DEPTH[:SPACE[:FIT]] (SPACE, FIT: linear or display)"
                    ))),
                }
            })
            .collect()
    }

    pub fn dehaze(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        header(ctx, "dehazing where it is hard", args);
        let mut rows = Vec::new();
        let all = "light:exact,light:stereo,light:none,moderate:exact,moderate:stereo,moderate:none,\
                   moderate:exact:display,dense:exact,dense:stereo,dense:none,ground:exact,ground:stereo,ground:none";
        let base = args.fit_config()?;
        for (fog, depth, color_space, fit_space) in cells(args, all)? {
            for seed in args.first_seed..args.first_seed + args.seeds {
                let cell = dehaze::Cell { fog, color_space, fit_space, depth, seed };
                let row = dehaze::run_cell(ctx, cell, args.seconds, &base)?;
                println!("{}", dehaze::markdown(std::slice::from_ref(&row)).lines().last().unwrap_or_default());
                println!("  medium: {}", row.medium_reason);
                rows.push(row);
            }
        }
        let md = dehaze::markdown(&rows);
        println!("\n{md}");
        write(args, "dehaze.md", &md)
    }

    pub fn render(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        header(ctx, "render speed at equal error", args);
        let budgets = [args.seconds / 6.0, args.seconds / 2.4, args.seconds];
        let mut rows = Vec::new();
        for seed in 1..=args.seeds {
            let scene = bench::render::street(seed, 12, 160, 96);
            for r in bench::render::run(ctx, seed, scene, &budgets)? {
                println!("{}", bench::render::markdown(std::slice::from_ref(&r)).lines().last().unwrap_or_default());
                rows.push(r);
            }
        }
        let md = format!("device: {}\n\n{}", ctx.describe(), bench::render::markdown(&rows));
        println!("\n{md}");
        write(args, "render.md", &md)
    }

    pub fn stream(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        println!("\n# a stream of frames\ndevice: {}\n", ctx.describe());
        if args.ring < 2 || args.frames <= args.ring {
            return Err(Error::Config(format!("--frames {} must exceed --ring {} (>= 2)", args.frames, args.ring)));
        }
        let mut base = args.fit_config()?;
        if let Some(age) = args.max_age {
            base.surface_max_age = age;
        }
        let mut md = String::new();
        for (fog, depth, color_space, fit_space) in cells(args, "moderate:exact")? {
            let base = scatternerf::fit::FitConfig { color_space: fit_space, ..base };
            for seed in 1..=args.seeds {
                let c = bench::stream::StreamConfig {
                    frames: args.frames,
                    ring: args.ring,
                    steps_per_frame: args.steps,
                    checkpoint_every: args.checkpoint,
                    fog,
                    depth,
                    color_space,
                    seed,
                    ..Default::default()
                };
                let rows = bench::stream::run(ctx, &base, &c, &mut |r| {
                    let scratch =
                        r.scratch.map(|(db, s)| format!("; from scratch {db:.2} dB in {s:.1} s")).unwrap_or_default();
                    println!(
                        "frame {}: add {:.3} s, dehaze {:.2} s, fit {:.2} s; dehazed {:.2} dB, input {:.2} dB, DCP {:.2} dB{scratch}",
                        r.frame, r.add_s, r.dehaze_s, r.fit_s, r.dehazed_db, r.input_db, r.dcp_db
                    );
                })?;
                let section = bench::stream::markdown(&c, base.surface_max_age, &rows);
                println!("\n{section}");
                md += &format!("## {fog}, {} depth, seed {seed}\n\n{section}\n", depth.name());
            }
        }
        let md = format!("device: {}\n\n{md}", ctx.describe());
        println!("\n{md}");
        write(args, "stream.md", &md)
    }

    pub fn scaling(ctx: &Arc<Context>, args: &Args) -> Result<()> {
        header(ctx, "scaling", args);
        let (rows, kernels) = bench::scaling::run(ctx, &scatternerf::fit::FitConfig::default(), 30)?;
        let md = format!(
            "{}\nGPU time by kernel, 12 frames of 128x80, one training submit (timestamps):\n\n{}",
            bench::scaling::markdown(&rows),
            bench::scaling::kernel_markdown(&kernels)
        );
        println!("{md}");
        write(args, "scaling.md", &md)
    }
}

fn run(ctx: &Arc<Context>, args: &Args) -> scatternerf::Result<()> {
    println!("# scatternerf micro-benchmark");
    println!("device: {}", ctx.describe());
    println!("rows per MLP pass: {}, median of {} runs after a warm-up\n", args.rows, args.repeats);
    let mut rows: Vec<Row> = Vec::new();

    let peak = bench_device(ctx, args, &mut rows)?;
    for shape in [
        MlpShape { n_in: 64, width: 64, hidden: 3, n_out: 64, output: Activation::None },
        MlpShape { n_in: 32, width: 64, hidden: 2, n_out: 16, output: Activation::None },
        MlpShape { n_in: 32, width: 128, hidden: 2, n_out: 16, output: Activation::None },
        MlpShape { n_in: 16, width: 32, hidden: 1, n_out: 4, output: Activation::Sigmoid },
    ] {
        bench_mlp(ctx, args, shape, peak, &mut rows)?;
    }
    bench_grid(ctx, args, &mut rows)?;

    println!("| measurement | value | unit | note |\n|---|---:|---|---|");
    for r in &rows {
        println!("| {} | {:.3} | {} | {} |", r.what, r.value, r.unit, r.note);
    }
    if let Some(path) = &args.csv {
        let mut f = std::fs::File::create(path).map_err(|e| scatternerf::Error::Config(format!("{path}: {e}")))?;
        let mut text = String::from("measurement,value,unit,note\n");
        for r in &rows {
            text.push_str(&format!("\"{}\",{},{},\"{}\"\n", r.what, r.value, r.unit, r.note));
        }
        f.write_all(text.as_bytes()).map_err(|e| scatternerf::Error::Config(format!("{path}: {e}")))?;
        println!("\nwrote {path}");
    }
    Ok(())
}

/// Peak FLOP/s, copy bandwidth, dispatch and submit overhead. Returns the peak in GFLOP/s.
fn bench_device(ctx: &Arc<Context>, args: &Args, rows: &mut Vec<Row>) -> scatternerf::Result<f64> {
    let invocations = 1u32 << 16;
    let copy_bytes = 64u64 << 20;
    let mut plan = MemoryPlan::new();
    let out = plan.add("bench.peak_out", u64::from(invocations) * 4, BufferKind::Storage)?;
    let a = plan.add("bench.copy_src", copy_bytes, BufferKind::Storage)?;
    let b = plan.add("bench.copy_dst", copy_bytes, BufferKind::Storage)?;
    let arena = Arena::new(ctx, plan, 1 << 30)?;

    let peak_k = BoundKernel::new(
        ctx,
        ctx.pipeline(&fp32_peak::DECL, &[fp32_peak::WG as i32])?,
        &fp32_peak::Bindings { out: arena.slice(out) }.slices(),
        "fp32_peak",
    )?;
    let iterations = 1024;
    let push = fp32_peak::Push { iterations, m: 0.999, c: 0.001 };
    let mut prog =
        Program::record(ctx, 4, true, |r| r.dispatch(&peak_k, push.bytes(), [invocations / fp32_peak::WG, 1, 1]))?;
    let ms = time_ms(&mut prog, args.repeats)?;
    let flop = u64::from(invocations) * u64::from(iterations) * fp32_peak::FLOP_PER_ITERATION;
    let peak = flop as f64 / (ms * 1e-3) / 1e9;
    rows.push(Row {
        what: "FP32 mul+add peak".into(),
        value: peak,
        unit: "GFLOP/s",
        note: format!("fp32_peak, {ms:.2} ms"),
    });

    let (sa, sb) = (arena.slice(a), arena.slice(b));
    let mut prog = Program::record(ctx, 4, true, |r| r.copy(sa, sb, "copy"))?;
    let ms = time_ms(&mut prog, args.repeats)?;
    rows.push(Row {
        what: "vkCmdCopyBuffer bandwidth".into(),
        value: 2.0 * copy_bytes as f64 / (ms * 1e-3) / 1e9,
        unit: "GB/s",
        note: "read + write, 64 MiB".into(),
    });

    let empty_k = BoundKernel::new(ctx, ctx.pipeline(&empty::DECL, &[empty::WG])?, &[], "empty")?;
    let n = 1000;
    let mut prog = Program::record(ctx, n, false, |r| {
        for _ in 0..n {
            r.dispatch(&empty_k, &[], [1, 1, 1])?;
        }
        Ok(())
    })?;
    let ms = wall_ms(&mut prog, args.repeats)?;
    rows.push(Row {
        what: "dispatch overhead".into(),
        value: ms * 1e3 / f64::from(n),
        unit: "us",
        note: "1000 empty dispatches in one submit".into(),
    });
    let mut prog = Program::record(ctx, 1, false, |_| Ok(()))?;
    let ms = wall_ms(&mut prog, args.repeats.max(20))?;
    rows.push(Row {
        what: "submit + wait overhead".into(),
        value: ms * 1e3,
        unit: "us",
        note: "empty command buffer".into(),
    });
    let mut prog = Program::record(ctx, 1, false, |r| r.dispatch(&empty_k, &[], [1, 1, 1]))?;
    let ms = wall_ms(&mut prog, args.repeats.max(20))?;
    rows.push(Row { what: "submit + wait, one dispatch".into(), value: ms * 1e3, unit: "us", note: String::new() });
    drop(prog);
    drop(empty_k);
    drop(peak_k);
    drop(arena);
    Ok(peak)
}

/// Both paths' forward and backward on one shape, plus a training step on the chosen path.
fn bench_mlp(
    ctx: &Arc<Context>,
    args: &Args,
    shape: MlpShape,
    peak: f64,
    rows: &mut Vec<Row>,
) -> scatternerf::Result<()> {
    let n = scatternerf::network::Mlp::round_capacity(args.rows);
    let mut fx = MlpFixture::new(ctx, shape, n, GradReduce::Partials, AdamConfig::default())?;
    let mut rng = Lcg(42);
    let params = fx.randomize_params(&mut rng)?;
    let n_in = shape.in_padded() as usize;
    let x: Vec<f32> = (0..n as usize * n_in)
        .map(|k| if k % n_in < shape.n_in as usize { rng.next_signed() as f32 } else { 0.0 })
        .collect();
    fx.upload_input(&x)?;
    let dy = vec![1e-3f32; n as usize * shape.out_padded() as usize];
    fx.upload_output_grad(&dy)?;
    let macs = shape.macs_per_row() as f64 * f64::from(n);
    let name = format!("MLP {}-{}x{}-{}", shape.n_in, shape.width, shape.hidden, shape.n_out);

    // Error of the forward output on the first rows, against the f64 reference.
    let check_rows = 64usize;
    let layout = fx.mlp.layout().clone();
    let p64: Vec<f64> = params.iter().map(|&v| f64::from(v)).collect();
    let x64: Vec<f64> = x[..check_rows * n_in].iter().map(|&v| f64::from(v)).collect();
    let reference_out = reference::mlp::forward(&layout, &p64, &x64, check_rows).pop().unwrap_or_default();

    for path in [MlpPath::PerLayer, MlpPath::Fused] {
        let mut fwd = Program::record(ctx, 16, true, |r| fx.mlp.record_forward_on(r, n, path))?;
        let ms_f = time_ms(&mut fwd, args.repeats)?;
        drop(fwd);
        let out = fx.download_output(check_rows as u32)?;
        let err = out.iter().zip(&reference_out).map(|(&g, &r)| (f64::from(g) - r).abs()).fold(0.0, f64::max);
        let gf = 2.0 * macs / (ms_f * 1e-3) / 1e9;
        rows.push(Row {
            what: format!("{name} forward, {path:?}"),
            value: gf,
            unit: "GFLOP/s",
            note: format!("{:.1}% of peak, {ms_f:.1} ms, max |err| {err:.1e} vs f64", 100.0 * gf / peak),
        });
        let mut bwd = Program::record(ctx, 32, true, |r| fx.mlp.record_backward_on(r, n, true, path))?;
        let ms_b = time_ms(&mut bwd, args.repeats)?;
        drop(bwd);
        // Backward = input gradients (2 FLOP/MAC) + weight gradients (2 FLOP/MAC).
        let gb = 4.0 * macs / (ms_b * 1e-3) / 1e9;
        rows.push(Row {
            what: format!("{name} backward, {path:?}"),
            value: gb,
            unit: "GFLOP/s",
            note: format!("{:.1}% of peak, {ms_b:.1} ms (input + weight gradients)", 100.0 * gb / peak),
        });
    }
    let m = fx.mlp.choose_path(ctx, PathChoice::Auto, n.min(8192), 3)?;
    fx.clear_optimizer()?;
    let mut step = Program::record(ctx, 64, true, |r| {
        fx.mlp.record_forward(r, n)?;
        fx.mlp.record_backward(r, n, false)?;
        fx.adam.record_step(r)
    })?;
    let ms = time_ms(&mut step, args.repeats)?;
    let breakdown: Vec<String> = step.timings().iter().map(|t| format!("{} {:.1}", t.label, t.ms)).collect();
    rows.push(Row {
        what: format!("{name} training step, engine picked {:?}", m.chosen),
        value: f64::from(n) / (ms * 1e-3) / 1e6,
        unit: "M rows/s",
        note: format!(
            "{ms:.1} ms/step; pick measured per-layer {:.2} ms vs fused {:.2} ms on {} rows; ms by kernel: {}",
            m.per_layer_ms.unwrap_or(0.0),
            m.fused_ms.unwrap_or(0.0),
            m.rows,
            breakdown.join(", ")
        ),
    });
    Ok(())
}

/// The default field's hash encoding and its backward scatter on `args.rows` random points:
/// points per second, with the forward's error against the f64 reference on the first points.
fn bench_grid(ctx: &Arc<Context>, args: &Args, rows: &mut Vec<Row>) -> scatternerf::Result<()> {
    let layout = FieldConfig::default().layout()?;
    let g = layout.config.grid;
    let grid_floats = layout.density_offset as usize;
    let n = args.rows as usize;
    let stride = layout.density.shape.in_padded() as usize;
    let dims = g.output_dims() as usize;
    let mut rng = Lcg(7);
    let params: Vec<f32> = (0..grid_floats).map(|_| rng.next_signed() as f32 * 1e-2).collect();
    let pos: Vec<f32> = (0..3 * n).map(|_| (0.5 * (rng.next_signed() + 1.0)) as f32).collect();
    let mut sc = Scratch::new(
        ctx,
        &[
            ("pos", (n * 12) as u64),
            ("levels", 16 * layout.levels.len() as u64),
            ("params", (grid_floats * 4) as u64),
            ("enc", (n * stride * 4) as u64),
            ("grads", (grid_floats as u64 + 1) * 8),
        ],
    )?;
    sc.put_f32("pos", &pos)?;
    sc.put_u32("levels", &he::level_table(&layout.levels, 0))?;
    sc.put_f32("params", &params)?;
    let name = format!("hash grid {}x{} (2^{} entries), {n} points", g.levels, g.features, g.log2_table);
    let groups = [kernels::groups_for(n as u32, he::WG), 1, 1];
    let fwd = BoundKernel::new(
        ctx,
        ctx.pipeline(&he::DECL, &he::spec(&layout))?,
        &he::Bindings {
            pos: sc.slice("pos"),
            levels: sc.slice("levels"),
            params: sc.slice("params"),
            enc: sc.slice("enc"),
        }
        .slices(),
        "hash_encode",
    )?;
    let push = he::Push { points: n as u32, out_stride: stride as u32 };
    let mut prog = Program::record(ctx, 1, true, |r| r.dispatch(&fwd, push.bytes(), groups))?;
    let ms = time_ms(&mut prog, args.repeats)?;
    drop(prog);
    let check = 64.min(n);
    let enc = sc.get_f32("enc", check * stride)?;
    let p64: Vec<f64> = params.iter().map(|&v| f64::from(v)).collect();
    let err = (0..check)
        .flat_map(|k| {
            let u = [0, 1, 2].map(|c| f64::from(pos[3 * k + c]));
            let want = reference::field::hash_encode(&layout, &p64, u);
            let got = enc[k * stride..k * stride + dims].to_vec();
            want.into_iter().zip(got).map(|(w, g)| (w - f64::from(g)).abs())
        })
        .fold(0.0, f64::max);
    rows.push(Row {
        what: format!("{name} forward"),
        value: n as f64 / (ms * 1e-3) / 1e6,
        unit: "M points/s",
        note: format!("{ms:.1} ms, max |err| {err:.1e} vs f64 (table values up to 1e-2)"),
    });
    let d_enc: Vec<f32> =
        (0..n * stride).map(|k| if k % stride < dims { rng.next_signed() as f32 } else { 0.0 }).collect();
    sc.put_f32("enc", &d_enc)?;
    // A training step's points: rays' 48 consecutive samples, across the cube (the contracted
    // scene) in a straight line of length 1; neighbouring invocations hit neighbouring entries.
    let mut rays = Vec::with_capacity(3 * n);
    while rays.len() < 3 * n {
        let o = [0.0; 3].map(|_: f64| 0.5 * (rng.next_signed() + 1.0));
        let d = [0.0; 3].map(|_: f64| rng.next_signed());
        let len = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-9);
        for s in 0..48 {
            rays.extend(
                d.map(|v| v / len).iter().zip(o).map(|(v, o)| (o + v * f64::from(s) / 48.0).clamp(0.0, 1.0) as f32),
            );
        }
    }
    rays.truncate(3 * n);
    // Built once each: the bindings read whichever points the buffer holds. The plain float
    // atomics against the merged scatter at several merge depths (levels no finer than the
    // resolution), where the device has both.
    let caps = ctx.caps();
    let mut variants = vec![(heb::decl(caps, false), 0)];
    if caps.float32_atomic_add && caps.subgroup_ops {
        variants = vec![(&heb::DECL_ATOMIC_FLOAT, 0)];
        variants.extend([16, 32, 64, 128, 256].map(|r| (&heb::DECL_MERGED, r)));
        variants.push((&heb::DECL_FIXED, 0));
    }
    for (decl, merge_res) in variants {
        let spec = heb::spec(decl, &layout, merge_res);
        let bwd = BoundKernel::new(
            ctx,
            ctx.pipeline(decl, &spec)?,
            &heb::Bindings {
                pos: sc.slice("pos"),
                levels: sc.slice("levels"),
                d_enc: sc.slice("enc"),
                grads: sc.slice("grads"),
            }
            .slices(),
            "hash_encode_backward",
        )?;
        let push = heb::Push { points: n as u32, in_stride: stride as u32 };
        let mut prog = Program::record(ctx, 1, true, |r| r.dispatch(&bwd, push.bytes(), groups))?;
        let merged = match spec.get(3) {
            Some(m) => format!(", {m} coarsest levels (resolution <= {merge_res}) merged"),
            None => String::new(),
        };
        for (points, p) in [("random", &pos), ("ray-ordered", &rays)] {
            sc.put_f32("pos", p)?;
            let ms = time_ms(&mut prog, args.repeats)?;
            rows.push(Row {
                what: format!("{name} backward, {points} points, {}{merged}", decl.name),
                value: n as f64 / (ms * 1e-3) / 1e6,
                unit: "M points/s",
                note: format!("{ms:.1} ms, {} atomic adds per point unmerged", g.levels * 8 * g.features),
            });
        }
    }
    Ok(())
}
