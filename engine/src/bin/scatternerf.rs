//! The `scatternerf` command line: `demo`, `fit`, `generate`. Run `scatternerf help`.

use scatternerf::data::color::ColorSpace;
use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::transforms;
use scatternerf::fit::{choose_medium, fit, Control, FitConfig, GpuScene, Progress};
use scatternerf::gpu::{Context, ContextOptions, DeviceSelector};
use scatternerf::model::MediumKind;
use scatternerf::report::{write_outputs, Report};
use std::io::Write;
use std::path::{Path, PathBuf};

const USAGE: &str = "scatternerf: fit a foggy multi-view clip, render it dehazed, report the fog

usage:
  scatternerf demo [--out DIR] [--medium auto|none|homogeneous] [--steps N] [--time S] [--seed S] [--device D]
      generate the built-in foggy street (DIR/scene), fit it, write outputs and the report
      to DIR (default out/demo) and print the table of what it reached
  scatternerf fit SCENE_DIR --out DIR [--medium auto|none|homogeneous] [--steps N] [--time S]
                  [--memory-budget MiB] [--color-space linear|display] [--seed S] [--device D]
      fit a scene in the instant-ngp / nerfstudio transforms.json layout
  scatternerf generate DIR [--fog none|homogeneous|height] [--sigma X] [--height-scale M]
                  [--frames N] [--width W] [--height H] [--seed S] [--color-space linear|display]
      write the built-in synthetic scene (frames, clear frames, depth, transforms.json)

--device takes an index or part of a device name (also SNF_DEVICE).";

struct Args {
    positional: Vec<String>,
    flags: Vec<(String, String)>,
}

fn parse(argv: &[String]) -> Result<Args, String> {
    let mut a = Args { positional: Vec::new(), flags: Vec::new() };
    let mut it = argv.iter();
    while let Some(x) = it.next() {
        if let Some(name) = x.strip_prefix("--") {
            let v = it.next().ok_or_else(|| format!("--{name} needs a value"))?;
            a.flags.push((name.to_string(), v.clone()));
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
    fn finish(&self) -> Result<(), String> {
        match self.flags.first() {
            Some((k, _)) => Err(format!("unknown option --{k} (see scatternerf help)")),
            None => Ok(()),
        }
    }
}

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
    Control::Continue
}

fn run_fit(
    scene_dir: &Path,
    out: &Path,
    config: &FitConfig,
    device: Option<String>,
    auto: bool,
) -> Result<Report, String> {
    let scene = transforms::load(scene_dir).map_err(|e| e.to_string())?;
    let mut config = *config;
    let reason = if auto {
        let (m, why) = choose_medium(&scene, config.color_space);
        config.field.medium = m;
        eprintln!("{why}");
        why
    } else {
        format!("requested: {:?}", config.field.medium)
    };
    let config = &config;
    let ctx = context(device)?;
    let (plan, _) = GpuScene::plan(&scene, config).map_err(|e| e.to_string())?;
    eprintln!(
        "scene {}: {} frames ({} test), device memory plan:\n{plan}",
        scene_dir.display(),
        scene.frames.len(),
        scene.split(scatternerf::data::Split::Test).count()
    );
    let fitted = fit(&ctx, &scene, config, &mut progress_bar).map_err(|e| e.to_string())?;
    eprintln!();
    let mut gpu = fitted.gpu;
    eprintln!("rendering {} frames and writing {}", scene.frames.len(), out.display());
    write_outputs(&mut gpu, &scene, &fitted.outcome, &reason, out).map_err(|e| e.to_string())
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
    println!("| dehazed vs clear ground truth | {} |", q(&e.dehazed));
    println!("| dark channel prior vs clear | {} |", q(&e.dcp_baseline));
    println!("| foggy input vs clear | {} |", q(&e.foggy_input));
    let f = &r.fog;
    println!(
        "\nfog: sigma_p {:.4} /unit (visibility {:.1}), airlight [{:.3}, {:.3}, {:.3}], medium {:?}",
        f.sigma_p, f.visibility, f.airlight[0], f.airlight[1], f.airlight[2], f.medium
    );
    if let (Some(s), Some(a)) = (e.sigma_p_error, e.airlight_error) {
        println!("fog error vs ground truth: sigma_p {:.1}%, airlight {:.3}", 100.0 * s, a);
    }
    if let Some(d) = e.depth_mae {
        println!("depth MAE {d:.3} units");
    }
    println!(
        "fit: {} steps in {:.1} s ({} skipped), {:.1} MiB device memory",
        r.fit.steps,
        r.fit.seconds,
        r.fit.skipped,
        r.memory_bytes as f64 / 1048576.0
    );
}

/// The config and whether the medium is to be chosen automatically.
fn fit_config(a: &mut Args, mut c: FitConfig) -> Result<(FitConfig, bool), String> {
    if let Some(s) = a.num::<u32>("steps")? {
        c.steps = s;
        c.adam.decay_steps = s;
    }
    if let Some(t) = a.num::<f64>("time")? {
        c.time_limit_s = t;
    }
    if let Some(s) = a.num::<u64>("seed")? {
        c.seed = s;
    }
    if let Some(m) = a.num::<u64>("memory-budget")? {
        c.memory_budget = m << 20;
    }
    c.color_space = color_space(a.take("color-space"))?;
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
        Some("field") => return Err("--medium field: the spatially varying medium is not built yet".into()),
        Some(o) => return Err(format!("--medium {o:?}: expected auto, none or homogeneous")),
    };
    Ok((c, auto))
}

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let result = (|| -> Result<(), String> {
        let Some(cmd) = argv.first() else { return Err(USAGE.into()) };
        let mut a = parse(&argv[1..])?;
        match cmd.as_str() {
            "help" | "--help" | "-h" => {
                println!("{USAGE}");
                Ok(())
            }
            "demo" => {
                let out = PathBuf::from(a.take("out").unwrap_or_else(|| "out/demo".into()));
                let device = a.take("device");
                // Sized for the 3-minute budget on a 2-core machine with lavapipe: ~600 steps.
                let d = FitConfig::default();
                let adam = scatternerf::network::AdamConfig { decay_steps: 600, ..d.adam };
                let defaults = FitConfig { steps: 600, time_limit_s: 150.0, adam, ..d };
                let (config, auto) = fit_config(&mut a, defaults)?;
                a.finish()?;
                let scene_dir = out.join("scene");
                let t = std::time::Instant::now();
                let sc = SyntheticConfig { seed: config.seed, ..Default::default() };
                synthetic::write(&sc, &scene_dir).map_err(|e| e.to_string())?;
                eprintln!(
                    "generated the built-in foggy street in {} ({:.1} s)",
                    scene_dir.display(),
                    t.elapsed().as_secs_f64()
                );
                let r = run_fit(&scene_dir, &out, &config, device, auto)?;
                print_table(&r);
                println!("total {:.1} s; outputs in {}", t.elapsed().as_secs_f64(), out.display());
                Ok(())
            }
            "fit" => {
                let scene = a.positional.first().cloned().ok_or("fit needs a SCENE_DIR")?;
                let out = a.take("out").ok_or("fit needs --out DIR")?;
                let device = a.take("device");
                let (config, auto) = fit_config(&mut a, FitConfig::default())?;
                a.finish()?;
                let r = run_fit(Path::new(&scene), Path::new(&out), &config, device, auto)?;
                print_table(&r);
                Ok(())
            }
            "generate" => {
                let dir = a.positional.first().cloned().ok_or("generate needs a DIR")?;
                let mut c = SyntheticConfig::default();
                let sigma = a.num::<f64>("sigma")?.unwrap_or(0.04);
                let hs = a.num::<f64>("height-scale")?.unwrap_or(4.0);
                c.fog = match a.take("fog").as_deref() {
                    None | Some("homogeneous") => FogModel::Homogeneous { sigma_p: sigma },
                    Some("none") => FogModel::None,
                    Some("height") => FogModel::Height { sigma_p: sigma, height_scale: hs },
                    Some(o) => return Err(format!("--fog {o:?}: expected none, homogeneous or height")),
                };
                c.frames = a.num("frames")?.unwrap_or(c.frames);
                c.width = a.num("width")?.unwrap_or(c.width);
                c.height = a.num("height")?.unwrap_or(c.height);
                c.seed = a.num("seed")?.unwrap_or(c.seed);
                c.color_space = color_space(a.take("color-space"))?;
                a.finish()?;
                let s = synthetic::write(&c, Path::new(&dir)).map_err(|e| e.to_string())?;
                println!("wrote {} frames to {dir}", s.frames.len());
                Ok(())
            }
            other => Err(format!("unknown command {other:?}\n\n{USAGE}")),
        }
    })();
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
